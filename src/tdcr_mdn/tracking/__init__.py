"""The one place that talks to MLflow: runs, tags, the model registry and typed sweep records.

``runs`` (the ``Tracker``), ``flatten`` (params and metrics of nested records), ``tags``
(the ``tdcr.*`` vocabulary), ``registry`` (the MDN as an MLflow model) and ``artifacts``
(job and sweep records, the model lookup).
"""

import os

# before MLflow is imported anywhere: no telemetry from a research pipeline's runs
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
# A tracking server that goes away mid-run fails a request in seconds when refused (3 retries
# 1-2-4 s apart) and within about 1.5 minutes when it hangs (20 s per attempt), instead of
# MLflow's 7 retries with doubling waits (over 4 minutes) of 120 s each; the environment wins.
HTTP_DEFAULTS = {
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "3",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "20",
}
for _name, _value in HTTP_DEFAULTS.items():
    os.environ.setdefault(_name, _value)
