"""Mixture density network over the robot's body: mixture maths, network, training."""

from tdcr_mdn.models.mixture import GaussianMixture

__all__ = ["GaussianMixture"]
