# @package _global_
# Fig. 10(b) in simulation: the nu ||Sigma_alpha|| weight of (33) on a deliberately poor model (N = 200).
#   python evaluate.py -m experiment=fig10b
#   python -m gpbal.compare multirun/fig10b/<time>   (theorem1.md: per-nu e_ss, mean ||Sigma_alpha||, best nu,
#                                                     smallest nu with falls; fig10_contours.png)
# Paper: nu = 0 large errors, nu = 10 best, 40/60 similar or slightly worse, > 80 fails to balance; the mean
# Sigma_alpha falls as nu grows. One GP (N = 200, cached once) serves every point. 64 initial conditions/point.
# Measured (2 runs x 1 s, N = 200): ||Sigma_alpha|| ~ 2e-4 against an MPC cost ~ 1e3, so the paper's nu <= 100
# moves the closed loop by < 1e-6 relative (even nu = 1e5 by ~0.1 %); to see a trade-off here widen the grid,
# e.g. controller.mpc.nu=0.0,1e3,1e4,1e5,1e6,1e7 on the command line.
defaults:
  - override /robot: furuta
  - override /controller: gpmpc
  - override /trajectory: composite_sine
experiment: fig10b
data:
  n_train: 200
eval:
  n_runs: 32
  seeds: [0, 1]
  duration: 10.0
  theorem1: true
hydra:
  sweeper:
    params:
      controller.mpc.nu: 0.0,10.0,40.0,60.0,80.0,100.0
