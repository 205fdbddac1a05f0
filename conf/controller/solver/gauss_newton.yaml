# @package controller.mpc
# Batched Gauss-Newton / Levenberg-Marquardt (gpbal/control/newton.py) on the matrix of
# gpbal/control/gn_curvature.py: controller/solver=gauss_newton. One warm-started iteration and no diagnostic
# gradient after it: the real-time fast path (at N = 800 one iteration is within 6.6e-6 of a converged solve,
# benchmarks/results/control_latency_b1_compiled_nofinalgrad.json; Table I unchanged against L-BFGS).
solver: gauss_newton
max_iter: 1
final_gradient: false
