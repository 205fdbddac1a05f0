# Cart-pole (Quanser IP02 + long 24-inch pendulum); parameters and mismatch presets in gpbal/robots/cartpole.py.
defaults:
  - robot_schema
name: cartpole
mismatch: none          # none | vendor_gap | hardware
params: {}              # nominal-parameter overrides, e.g. {M_p: 0.25}
x0_std: [0.02, 0.02, 0.03, 0.05]   # x_c (m), x_c_dot (m/s), alpha, alpha_dot about the reference at t = 0
eic_gains: {k0: 1.0, k1: 2.0, k_p: 5.0, k_d: 5.0, eps: 0.1}   # EIC_GAINS in gpbal/robots/cartpole.py
# The dynamics do not depend on the cart position (as the Furuta's do not on theta).
gp_inputs: [x_c_dot, alpha, alpha_dot, alpha_ddot]
mpc:
  # Cart errors in metres are ~1/3 of the Furuta's in radians. GP, nominal, 8 runs x 5 s on the sine:
  # q1 = [1e4, 100], q3 = [1e4, 1e3] gave 0.024 m; these, 0.020 m (0 falls either way).
  q1: [100000.0, 1000.0]
  q2: [100.0, 100.0]
  q_alpha: [1.0, 0.1]
  q3: [100000.0, 10000.0]
  alpha_d_max: 0.3
