# @package controller.mpc
# Batched L-BFGS (gpbal/control/optim.py): controller/solver=lbfgs. Warm-started from the shifted plan and the
# previous step's curvature scale.
solver: lbfgs
max_iter: 15         # 15 vs 30 warm-started iterations: identical closed loop (3.713 vs 3.710 deg, 0.292 deg;
                     # Furuta nominal, 4 runs x 10 s) at 2.6x less time
history: 8
gradient: autograd   # L-BFGS has no linearisation to take its gradient from
