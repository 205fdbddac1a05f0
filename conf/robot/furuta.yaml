# Furuta pendulum (Quanser SRV02 + ROTPEN), paper Appendix II.A; parameters in gpbal/robots/furuta.py.
defaults:
  - /robot_schema@_here_
name: furuta
mismatch: none          # none | efficiency | vendor_gap | hardware
params: {}              # nominal-parameter overrides, e.g. {m_p: 0.13}
# MPC weights. The paper's Q1 = Q3 = diag(1000, 100), R = 10 fought the non-minimum-phase transient in a
# prototype (docs/design.md); Q1 = diag(1000, 10), R = 1 with the extended-state Riccati terminal weight worked.
mpc:
  q1: [1000.0, 10.0]
  q2: [100.0, 100.0]
  q_alpha: [1.0, 0.1]
  q3: [1000.0, 100.0]
  # r_w = r_uf = 1, alpha_d_max = 0.5 and the inverse dynamics (17)'s gains, the paper's k_p = k_d = 5, eps = 0.1,
  # are the library's defaults (gpbal.control.settings.CostWeights, MPCSettings)
  # controller=gpmpc's solver here (controller/solver=lbfgs picks L-BFGS): one warm-started Gauss-Newton
  # iteration; the four Table I GP cells with it equal the L-BFGS ones (nominal composite sine 3.848 +- 0.454 /
  # 0.291 deg, 96 runs x 10 s, 0 falls; measured with final_gradient=false, which skips a diagnostic pass, not
  # a step), 1.5-2.3 min per cell instead of 25-27
  # one iteration, and (GaussNewton's default) cost, gradient and matrix from one linearised
  # rollout (docs/solver_profile.md): Table I's nominal cells the same as with autograd's gradient of the full
  # cost (96 runs x 10 s: composite sine 4.115 +- 0.437 / 0.314 deg against 4.113 +- 0.437 / 0.314, square wave
  # 7.261 +- 0.116 / 0.162 against the same), the B = 1 control step 37.6 -> 11.9 ms; the Theorem 1 / Fig. 10
  # presets keep autograd (the full cost (33), nu summed over the horizon)
  solver:
    _target_: gpbal.control.solvers.GaussNewton
    max_iter: 1
