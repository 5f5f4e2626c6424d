"""Mixture density network over the robot's body: mixture maths, network, training.

``GaussianMixture`` (batched 3-D mixtures with upper-triangular precision factors, metres)
and ``MixtureDensityNetwork`` (tendon displacements -> mixture; ``load`` from a checkpoint
or an MLflow ``models:/``/``runs:/`` URI, ``predict``). Training lives in ``module``
(LightningModule), ``collapse`` (mode-collapse metrics) and ``sweep`` (MLflow runs).
"""

from tdcr_mdn.models.mixture import GaussianMixture
from tdcr_mdn.models.network import MixtureDensityNetwork

__all__ = ["GaussianMixture", "MixtureDensityNetwork"]
