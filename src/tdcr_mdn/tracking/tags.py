"""The one tag vocabulary of every MLflow run the project writes (``tdcr.*``).

Filter runs in the MLflow UI or ``search_runs`` with them, e.g.
``tags.`tdcr.stage` = 'evaluate'``. Each stage tags its runs with ``STAGE``:

=================  ==========================================================
``train-sweep``    a multirun's parent (one per command line)
``train``          one training job (a child of its sweep's parent)
``evaluate``       one evaluation of one model on one split
``plan``           one task set in one environment (parent)
``plan-task``      one planning task (child)
``simulate``       one data-set generation
``bench``          one benchmark target
``train-risk``     the whole-shape risk model's training (fits and offset network)
``risk``           one validation of the risk model against the simulated robot
``plan-study``     one reading of the planning study
=================  ==========================================================

Runs go to one experiment per kind of work, ``<tracking.project>/<tracking.kind>``
(:mod:`tdcr_mdn.tracking.experiments`): the pipeline's to ``tdcr-mdn/...``, everything else to
``tdcr-mdn-adhoc/...`` (``conf/tracking/default.yaml``).
"""

from __future__ import annotations

STAGE = "tdcr.stage"
STATUS = "tdcr.status"  # running | done (train jobs) | finished (plan tasks)
OVERRIDES = "tdcr.overrides"  # the command-line overrides of the job or multirun

# identity keys: a re-run with the same key finds (and resumes) the same run
PARENT_KEY = "tdcr.parent_key"
JOB_KEY = "tdcr.job_key"
PLAN_KEY = "tdcr.plan_key"
TASK_KEY = "tdcr.task_key"

# the train-sweep parent
SWEPT_KEYS = "tdcr.swept_keys"
SELECTED_JOB = "tdcr.selected_job"
REGISTERED = "tdcr.registered"  # "<job>:<model dir hash>@<registry version>"
# a finished job logged into a store that lacked it, without retraining: the run it was
# trained in (in the store it was trained against)
RELOGGED_FROM = "tdcr.relogged_from"

# links from an evaluation or a plan to the model and data it used
MODEL_URI = "tdcr.model_uri"
MODEL_RUN = "tdcr.model_run_id"
MODEL_JOB = "tdcr.model_job"
SWEEP_PARENT = "tdcr.sweep_parent_run_id"
DATA = "tdcr.data"
DATA_SHA = "tdcr.data_sha256"

# ... and which registered version, sweep and training data that model is
MODEL_VERSION = "tdcr.model_version"  # "<registered name>/<version>" of the model
MODEL_ALIASES = "tdcr.model_aliases"  # that version's aliases ("champion"), comma-separated
SWEEP = "tdcr.sweep"  # the sweep (its name) the model came from
MODEL_DATA_SHA = "tdcr.model_data_sha256"  # data.sha256 of the model's training job

# a sweep's child that the selection chose (its model is the registered one)
SELECTED = "tdcr.selected"

# simulate and bench
REUSED = "tdcr.reused"
BENCH = "tdcr.bench"

# an experiment of an SQLite store: the store file it was last used from (its artifact
# locations follow a copied or moved store: tdcr_mdn.tracking.locations)
STORE_DB = "tdcr.store_db"

# MLflow's own tags
MLFLOW_PARENT = "mlflow.parentRunId"
MLFLOW_RUN_NAME = "mlflow.runName"
