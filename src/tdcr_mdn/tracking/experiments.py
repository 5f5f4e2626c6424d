"""One MLflow experiment per kind of work: ``<tracking.project>/<tracking.kind>``.

Each primary config sets ``tracking.kind`` (``simulate``, ``sweeps``, ``evaluate``,
``plan``, ``bench``, ``risk``); ``tracking.project`` is ``tdcr-mdn-adhoc`` unless the command
says ``tracking.project=tdcr-mdn``, as the pipeline's commands (``dvc.yaml``, the Makefile's
``bench``, ``risk-full`` and ``plan-study``) do. So the pipeline's runs are in
``tdcr-mdn/<kind>`` and a command run by hand, a nano or smoke run or a test is in
``tdcr-mdn-adhoc/<kind>``. Each experiment is described (:func:`experiment_description`).
"""

from __future__ import annotations

# one MLflow experiment per kind of work, <tracking.project>/<tracking.kind>
PIPELINE_PROJECT = "tdcr-mdn"  # what dvc.yaml and the Makefile pass; the default is ad hoc
EXPERIMENT_DESCRIPTIONS = {
    "simulate": "Data-set generations of the simulated lab (tdcr-simulate): one run each, "
    "tagged with the data set's sha256.",
    "sweeps": "Training sweeps (tdcr-train -m): a parent per sweep (per-K metrics "
    "val_nll/kXX, the selected/* values, the NLL-vs-K figure) with a child per job "
    "(params incl. model.n_components, final metric best/val/nll). Compare the children "
    "on model.n_components vs best/val/nll (README, 'MLflow experiments').",
    "evaluate": "Evaluations of one model on one split (tdcr-evaluate), linked to the "
    "model's registered version, sweep and training data.",
    "plan": "Planning (tdcr-plan: a parent per task set, a child per task) and readings of "
    "the planning study (tdcr-plan-study).",
    "bench": "Benchmarks (tdcr-bench): one run per target.",
    "risk": "The whole-shape risk model: its training (tdcr-train-risk) and its validation "
    "against the simulated robot (tdcr-risk).",
}


def experiment_description(kind: str | None, project: str | None) -> str:
    """The description of the experiment ``<project>/<kind>`` (ad hoc when ``project`` is
    given and not the pipeline's)."""
    text = EXPERIMENT_DESCRIPTIONS.get(str(kind), "tdcr-mdn runs.")
    if project and project != PIPELINE_PROJECT:
        text += (
            f" Ad hoc ({project}): commands run by hand, nano/smoke data and tests; the "
            f"pipeline's runs (dvc repro, make) are in {PIPELINE_PROJECT}/{kind}."
        )
    return text
