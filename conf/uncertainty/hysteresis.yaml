# Tendon friction and slack as a Prandtl-Ishlinskii sum of play operators per tendon
# (tdcr_mdn.sim.hysteresis). Lengths in metres.
name: hysteresis
play_half_widths: [0.05e-3, 0.15e-3, 0.3e-3]  # m: half-width r_j of each play band
play_weights: [0.25, 0.25, 0.25]               # w_j; direct_weight + sum(w_j) = 1
direct_weight: 0.25                            # share of the motion passed on without play
tendon_scale: [1.0, 1.0, 1.0, 1.5]             # r_j factor per tendon: the helical one rubs more
trial_noise_std: 0.02e-3                       # m: Gaussian scatter of each effective displacement
initial_state: random                          # play state of a start: uniform in its band
