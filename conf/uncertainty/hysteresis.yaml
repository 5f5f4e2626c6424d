# Tendon friction and slack as a Prandtl-Ishlinskii sum of play operators per tendon
# (tdcr_mdn.sim.hysteresis). Lengths in metres.
# Approaching a target from below vs above shifts a tendon's effective displacement by
# 2 sum(w_j r_j) = 0.4 mm (0.6 mm for the helix). Over 10 random feasible starts at 40 random
# targets of the 0.2 m robot this gives a tip spread of 1.6 mm RMS radius (median; 0.7-2.1 mm
# for the 10-90 % of targets) and 4.3 mm largest tip-to-tip distance (median).
defaults:
  - schema
  - _self_

name: hysteresis
play_half_widths: [0.08e-3, 0.24e-3, 0.48e-3] # m: half-width r_j of each play band
play_weights: [0.25, 0.25, 0.25]               # w_j; direct_weight + sum(w_j) = 1
direct_weight: 0.25                            # share of the motion passed on without play
tendon_scale: [1.0, 1.0, 1.0, 1.5]             # r_j factor per tendon: the helical one rubs more
trial_noise_std: 0.02e-3                       # m: Gaussian scatter of each effective displacement
initial_state: random                          # play state of a start: uniform in its band
