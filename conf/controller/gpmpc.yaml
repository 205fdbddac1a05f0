# The paper's learning controller: GP inverse dynamics (16)-(17) + batched gradient-based MPC (25)-(34).
# Defaults stand in gpbal/control/settings.py (MPCSettings, ExecutionSettings) and gpbal/control/solvers.py (one
# dataclass per solver); this file sets what the CLI changes, and the robot's weights (robot.mpc).
defaults:
  - /learning_schema@_here_
  - execution@mpc.execution: default  # ExecutionSettings' fields (gpbal.config.schema), set as controller.mpc.execution.*
  - _self_
  - solver: null     # controller/solver=lbfgs | gauss_newton (controller.solver.*); unset: the robot's (robot.mpc.solver.*)
name: gpmpc
model: gp            # gp | oracle (the plant's analytic f_theta, kappa_alpha in place of the GPs)
mpc:
  _target_: gpbal.control.settings.MPCSettings
  horizon: 27        # paper: H = 27 at dt = 20 ms
  # the cost's weights (gpbal.control.settings.CostWeights): the robot's (robot.mpc.*, defaults in CostWeights)
  q1: ${robot.mpc.q1}
  q2: ${robot.mpc.q2}
  q_alpha: ${robot.mpc.q_alpha}
  q3: ${robot.mpc.q3}
  r_w: ${robot.mpc.r_w}
  r_uf: ${robot.mpc.r_uf}
  nu: ${robot.mpc.nu}                    # paper: nu = 1
  alpha_d_max: ${robot.mpc.alpha_d_max}
  alpha_d_weight: ${robot.mpc.alpha_d_weight}
  input_bound: ${robot.mpc.input_bound}  # fraction of the actuator limits the plan's u_d, u_f should stay in
  data_bound: ${robot.mpc.data_bound}    # >0: soft bound of w, u_f to this multiple of the GP training box (0: off)
  input_weight: ${robot.mpc.input_weight}
  nu_scale: raw      # raw ((33) as printed) | prior (Sigma_alpha / gp_alpha's prior variance: dimensionless nu)
  nu_horizon: step   # step ((33): Sigma_alpha at step k only) | sum (over the plan's inputs z(0..H))
  terminal: riccati  # riccati (extended-state DARE, Lemma 3) | given (q3 on e_theta)
  covariance: true   # propagate (27b) and add tr(Q Sigma) (solvers that differentiate by autograd)
  k_p: ${robot.mpc.k_p}   # inverse dynamics (17); Furuta: the paper's k_p = k_d = 5, eps = 0.1
  k_d: ${robot.mpc.k_d}
  eps: ${robot.mpc.eps}
  execution:         # gpbal.control.settings.ExecutionSettings: speed only, the same iterates
    compile_cache_dir: ${paths.cache_dir}/inductor  # compiled artefacts reused by later processes
robust:
  enabled: false
variance: lowrank    # exact | lowrank (rank chosen for < variance_tol relative error on the data region);
                     # 2.6x faster cost at B = 1024, same closed loop as exact (see max_iter)
variance_tol: 1.0e-3
