# @package _global_
# Fig. 10(a) in simulation: tracking/balance error vs training-set size N (Furuta, composite sine).
#   python evaluate.py -m experiment=fig10a
# The EIC reference has no N, so it is one extra single run written into the same sweep directory
# (a sweep over controller x N would repeat the identical EIC point once per N):
#   python evaluate.py experiment=fig10a controller=eic hydra.run.dir=multirun/fig10a/<time>/eic
# then: python -m gpbal.compare multirun/fig10a/<time>   (Theorem 1 sweep detected: theorem1.md/csv/json)
# nu = 1 is the gpmpc default and the paper's value for its learned controllers (Sec. VI-A); the Fig. 10(a)
# text does not give another. Each point: 32 x 2 seeds = 64 initial conditions in one batch, 10 s.
defaults:
  - override /robot: furuta
  - override /controller: gpmpc
  - override /trajectory: composite_sine
experiment: fig10a
eval:
  n_runs: 32
  seeds: [0, 1]
  duration: 10.0
  theorem1: true
hydra:
  sweeper:
    params:
      data.n_train: 200,400,600,800
