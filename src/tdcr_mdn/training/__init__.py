"""The train stage: idempotent jobs, the sweep summary and its Hydra callback."""
