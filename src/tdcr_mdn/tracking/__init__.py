"""The one place that talks to MLflow: runs, tags, the model registry and typed sweep records.

``runs`` (the ``Tracker``), ``flatten`` (params and metrics of nested records), ``tags``
(the ``tdcr.*`` vocabulary), ``registry`` (the MDN as an MLflow model) and ``artifacts``
(job and sweep records, the model lookup).
"""

import os

# before MLflow is imported anywhere: no telemetry from a research pipeline's runs
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
