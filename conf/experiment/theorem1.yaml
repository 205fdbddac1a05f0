# @package _global_
# Theorem 1 statistically: measured steady-state error e_ss against the bound (47)-(48) and its trend in the
# training-set size N and the variance weight nu, over 64 initial conditions per point.
#   python evaluate.py -m experiment=theorem1
#   python -m gpbal.compare multirun/theorem1/<time>   (theorem1.md/csv/json: Spearman rho with bootstrap CIs)
# Grid: N x nu x data.split_seed (which N samples are drawn from the pool: two GPs per N, so the trend is
# not one training draw's luck) = 3 x 3 x 2 = 18 GP points; 6 GPs trained and cached, nu reuses them.
# Cost: each point is a 64-run, 10 s GP-MPC batch (~15-25 min on one core here); joblib runs points in
# parallel (hydra/launcher=joblib hydra.launcher.n_jobs=...).
defaults:
  - override /robot: furuta
  - override /controller: gpmpc
  - override /trajectory: composite_sine
experiment: theorem1
eval:
  n_runs: 32
  seeds: [0, 1]
  duration: 10.0
  theorem1: true
hydra:
  sweeper:
    params:
      data.n_train: 200,400,800
      controller.mpc.nu: 0.0,1.0,10.0
      data.split_seed: 0,1
