# Deterministic robot: the backbone feels exactly the commanded displacements, whatever the path.
defaults:
  - schema
  - _self_

name: none
play_half_widths: []
play_weights: []
direct_weight: 1.0
tendon_scale: []
trial_noise_std: 0.0
initial_state: centred
