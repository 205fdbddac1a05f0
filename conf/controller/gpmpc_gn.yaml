# gpmpc with the warm-started Gauss-Newton solver, two iterations per control step (the Fig. 10 sweeps);
# the same as controller=gpmpc controller/solver=gauss_newton (settings and measurements in solver/gauss_newton.yaml).
defaults:
  - gpmpc
  - override solver: gauss_newton
  - _self_
