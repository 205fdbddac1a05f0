# @package _global_
# Fig. 10(b) in simulation: the variance weight nu of (33) on a poor model, the fig10a N = 50 GP of draw 0
# (same pool, noise and fit, so its cached checkpoint is reused): faithful step-k term and the horizon sum.
#   python evaluate.py -m experiment=fig10b hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python -m gpbal.compare <sweep dir>
# nu_scale=prior is nu_scale=raw with nu divided by gp_alpha's prior variance (test_mpc), the same closed loop.
defaults:
  - override /robot: furuta
  - override /controller: gpmpc
  - override /trajectory: composite_sine
experiment: fig10b
robot:
  mpc:
    solver:  # the Furuta's one-iteration Gauss-Newton (conf/robot/furuta.yaml)
      gradient: autograd  # the full cost (33), tr(Q Sigma) included, as its results in docs/results.md were run
data:
  n_train: 50
  split_seed: 0
  n_test: 1000
  collector:
    n_swings: 300
    position_noise_std: [0.0030680, 0.0030680]
eval:
  n_runs: 16
  seeds: [0]
  duration: 12.566370614359172
  steady_fraction: 0.5
  theorem1: true
hydra:
  sweeper:
    params:
      controller.mpc.nu_horizon: step,sum
      controller.mpc.nu: 0.0,1.0e3,1.0e4,3.0e4,1.0e5,3.0e5,1.0e6,3.0e6,1.0e7,3.0e7,1.0e8
