"""The simulated lab: tendon hysteresis, depth cameras and the data-collection protocol."""
