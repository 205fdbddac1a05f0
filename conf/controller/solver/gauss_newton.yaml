# @package controller.mpc
# Batched Gauss-Newton / Levenberg-Marquardt (gpbal/control/newton.py) on the matrix of
# gpbal/control/gn_curvature.py: controller/solver=gauss_newton. Two warm-started iterations (the Fig. 10
# sweeps' setting; at N = 800 one is already within 6.6e-6 of a converged solve,
# benchmarks/results/control_latency_b1_compiled_nofinalgrad.json).
solver: gauss_newton
max_iter: 2
