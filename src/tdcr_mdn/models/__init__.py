"""Mixture density network over the robot's body: mixture maths, network, training module.

``GaussianMixture`` (batched 3-D mixtures with upper-triangular precision factors, metres)
and ``MixtureDensityNetwork`` (tendon displacements -> mixture; ``save``/``load`` of plain
checkpoint files, ``predict``). ``module`` holds the LightningModule, ``collapse`` the
mode-collapse metrics, ``fast`` the fused forward passes, ``figures`` the training figures.
MLflow-held models (``models:/``, ``runs:/``) load with ``tdcr_mdn.tracking.registry``.
"""

from tdcr_mdn.models.mixture import GaussianMixture
from tdcr_mdn.models.network import MixtureDensityNetwork

__all__ = ["GaussianMixture", "MixtureDensityNetwork"]
