# Furuta pendulum (Quanser SRV02 + ROTPEN), paper Appendix II.A; parameters in gpbal/robots/furuta.py.
defaults:
  - robot_schema
name: furuta
mismatch: none          # none | efficiency | vendor_gap | hardware
params: {}              # nominal-parameter overrides, e.g. {m_p: 0.13}
x0_std: [0.05, 0.05, 0.03, 0.05]   # theta, theta_dot, alpha, alpha_dot about the reference at t = 0
eic_gains: {k0: 4.0, k1: 4.0, k_p: 5.0, k_d: 5.0, eps: 0.1}
# The Furuta's dynamics do not depend on theta1 (DESIGN.md §4); the paper's full set adds "theta".
gp_inputs: [theta_dot, alpha, alpha_dot, alpha_ddot]
