"""The one place that talks to MLflow: runs, tags, the model registry and typed sweep records."""
