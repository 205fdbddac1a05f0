# @package _global_
# Theorem 1 on a joint grid: measured e_ss against the bound (47)-(48) in N and nu (fig10a's pool and fit).
#   python evaluate.py -m experiment=theorem1 hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python -m gpbal.compare <sweep dir>
defaults:
  - override /robot: furuta
  - override /controller: gpmpc
  - override /trajectory: composite_sine
experiment: theorem1
robot:
  mpc:
    solver:  # the Furuta's one-iteration Gauss-Newton (conf/robot/furuta.yaml)
      gradient: autograd  # the full cost (33), tr(Q Sigma) included, as its results in docs/results.md were run
data:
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
      data.n_train: 100,400,1600
      controller.mpc.nu: 0.0,1.0e4,1.0e6
      data.split_seed: 0,1
