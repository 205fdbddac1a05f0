# gpmpc with the warm-started Gauss-Newton solver, one iteration per control step and no diagnostic gradient
# after it (the real-time fast path: Table I unchanged against L-BFGS, docs/results.md); the Fig. 10 sweeps use it.
# The same as controller=gpmpc controller/solver=gauss_newton.
defaults:
  - gpmpc
  - override solver: gauss_newton
  - _self_
