"""tdcr-mdn: probabilistic kinematics of tendon-driven continuum robots.

Cosserat-rod simulation of a path-dependent tendon robot, mixture density
networks over its body, and collision-aware motion planning.
"""

__version__ = "0.1.0"
