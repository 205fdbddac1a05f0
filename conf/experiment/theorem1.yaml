# @package _global_
# Theorem 1 statistically: measured steady-state error e_ss against the bound (47)-(48) and its trend in the
# training-set size N and the variance weight nu, over 64 initial conditions per point.
#   python evaluate.py -m experiment=theorem1 hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python -m gpbal.compare multirun/theorem1/<time>   (theorem1.md/csv/json: Spearman rho with bootstrap CIs)
# Grid: N x nu x data.split_seed (which N samples are drawn from the pool: two GPs per N, so the trend is
# not one training draw's luck) = 3 x 3 x 2 = 18 GP points; 6 GPs trained and cached, nu reuses them.
# Data and solver as fig10a/fig10b (0.003 rad label noise, controller=gpmpc_gn; measurements in
# conf/experiment/fig10a.yaml). nu: 0 and the two values where fig10b (N = 200) saw the weight act without a
# fall (1e5: theta RMSE 30.3 deg, 1e6: 27.8, against 30.6 at nu = 0; 1e7 fell). Session 5: 18 points, 0 falls,
# ~2 minutes per point on one core; results in README "Measured so far".
defaults:
  - override /robot: furuta
  - override /controller: gpmpc_gn
  - override /trajectory: composite_sine
experiment: theorem1
data:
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
      data.n_train: 200,400,800
      controller.mpc.nu: 0.0,1.0e5,1.0e6
      data.split_seed: 0,1
