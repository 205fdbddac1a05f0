# @package _global_
# Fig. 10(a) in simulation: tracking/balance error vs training-set size N (Furuta, composite sine).
#   python evaluate.py -m experiment=fig10a hydra/launcher=joblib hydra.launcher.n_jobs=2
# The EIC reference has no N, so it is one extra single run written into the same sweep directory
# (a sweep over controller x N would repeat the identical EIC point once per N):
#   python evaluate.py experiment=fig10a controller=eic hydra.run.dir=multirun/fig10a/<time>/eic
# then: python -m gpbal.compare multirun/fig10a/<time>   (Theorem 1 sweep detected: theorem1.md/csv/json)
#
# Departures from the plain defaults, each measured (README "Measured so far", Fig. 10 sweeps):
# - label noise: 0.003 rad white noise on the logged positions (about 2 encoder counts). On noise-free
#   simulated data the GP is already accurate at N = 200 (theta RMSE 3.85 deg) and N moves the closed loop
#   by run-to-run noise only (session 2: e_ss 0.262 / 0.433 / 0.271 for N = 200 / 400 / 600). With the
#   noise, 8 runs x 10 s: theta RMSE 30.7 deg at N = 200 against 10.4 deg at N = 800, e_ss 0.897 vs 0.805;
#   the paper's own N = 200 model "barely achieved the balancing and tracking tasks with large errors".
# - two training draws per N (data.split_seed: which N samples of the pool): the runs of one point share
#   one GP and reach the same periodic orbit (e_ss spread ~1e-8 over 64 initial conditions), so the
#   statistic's variability lives in the training set. The compare command's bootstrap resamples the draws
#   within each N as well as the runs within each draw.
# - controller=gpmpc_gn: the warm-started Gauss-Newton solver, two iterations per control step (see its yaml).
# nu = 1 is the gpmpc default and the paper's value for its learned controllers (Sec. VI-A); the Fig. 10(a)
# text does not give another. Each point: 32 x 2 seeds = 64 initial conditions in one batch, 10 s.
defaults:
  - override /robot: furuta
  - override /controller: gpmpc_gn
  - override /trajectory: composite_sine
experiment: fig10a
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
      data.n_train: 200,400,600,800
      data.split_seed: 0,1
