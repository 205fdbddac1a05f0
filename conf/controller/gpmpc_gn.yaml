# gpmpc with the warm-started Gauss-Newton solver, two iterations per control step (the Fig. 10 sweeps):
# at N = 800 one iteration is already within 6.6e-6 of a converged solve
# (benchmarks/results/control_latency_b1_compiled_nofinalgrad.json), and a 64-run, 10 s Furuta point takes
# ~2 minutes instead of ~20 with L-BFGS.
defaults:
  - gpmpc
  - _self_
mpc:
  solver: gauss_newton
  max_iter: 2
