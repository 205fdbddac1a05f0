# gpmpc with the warm-started Gauss-Newton solver, one iteration per control step and no diagnostic gradient
# after it (the real-time fast path: Table I unchanged against L-BFGS, docs/results.md); the Fig. 10 sweeps use it.
defaults:
  - gpmpc
  - override solver: gauss_newton
  - _self_
mpc:
  max_iter: 1
  final_gradient: false
