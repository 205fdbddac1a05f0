# @package _global_
# Fig. 10(b) in simulation: the nu ||Sigma_alpha|| weight of (33) on a deliberately poor model (N = 200).
#   python evaluate.py -m experiment=fig10b hydra/launcher=submitit_local
#   python -m gpbal.compare multirun/fig10b/<time>   (theorem1.md: per-nu e_ss, mean ||Sigma_alpha||, best nu,
#                                                     smallest nu with falls; fig10_contours.png)
# Paper: nu = 0 large errors, nu = 10 best, 40/60 similar or slightly worse, > 80 fails to balance; the mean
# Sigma_alpha falls as nu grows. One GP (N = 200, cached once) serves every point. 64 initial conditions/point.
# The data, solver (controller=gpmpc_gn) and label noise are fig10a's (measurements in conf/experiment/fig10a.yaml):
# the N = 200 model is the same GP as fig10a's split-0 point.
# Departure: the grid is log-spaced, not the paper's 0..100. Measured (8 runs x 10 s, N = 200, label noise):
# ||Sigma_alpha|| ~ 2e-3 (rad/s^2)^2 against an MPC cost ~ 5e3, so nu <= 100 moves the cost by < 1e-4 relative;
# measured on this grid (session 5): theta RMSE 30.6 deg for nu <= 1e4, 30.3 at 1e5, 27.8 at 1e6 (best), all 64
# runs fall at 1e7 and 1e8. nu = 10 (the paper's best) is kept as the "paper's value" point.
# The paper's grid is one override away: controller.mpc.nu=0.0,10.0,40.0,60.0,80.0,100.0
defaults:
  - override /robot: furuta
  - override /controller: gpmpc_gn
  - override /trajectory: composite_sine
experiment: fig10b
data:
  n_train: 200
  collector:
    position_noise_std: [0.003, 0.003]
eval:
  n_runs: 32
  seeds: [0, 1]
  duration: 10.0
  theorem1: true
hydra:
  sweeper:
    params:
      controller.mpc.nu: 0.0,10.0,1.0e4,1.0e5,1.0e6,1.0e7,1.0e8
