"""Reduced GP mean: the pivoted factor is exact where it must be, the full-rank reduction is the exact mean, and the
predictor's reduced mean stays within its measured tolerance, consistent between its graph and no-graph paths."""

import torch

from gpbal.gp import TrainedGP
from gpbal.gp.reduced_mean import _truncated, greedy_pivots


def _gp(n: int = 300, lengthscale: float = 1.5, seed: int = 0) -> TrainedGP:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 3, generator=g, dtype=torch.float64) * 4 - 2
    y = torch.cat([torch.sin(x[:, :1]) * torch.cos(x[:, 1:2]) + 0.3 * x[:, 2:3], x[:, :1] ** 2 - x[:, 1:2]], 1)
    y = y + 0.01 * torch.randn(n, 2, generator=g, dtype=torch.float64)
    return TrainedGP.from_hyperparameters(x, y, ["a", "b", "c"], ["y1", "y2"], [lengthscale, lengthscale, 3.0], 1.0,
                                          1e-4)


def test_greedy_pivots_reproduce_the_pivot_rows_and_the_whole_kernel_at_full_rank():
    pred = _gp(n=60).predictor()
    K = pred.train_kernel()
    L, piv, rank = greedy_pivots(K, 20)
    for j in range(K.shape[0]):
        idx = piv[j, : int(rank[j])]
        assert len(set(idx.tolist())) == len(idx)  # no pivot twice
        # the pivoted factor is exact on its pivots' rows: K_ZX = L_Z L^T
        torch.testing.assert_close((L[j] @ L[j].mT)[idx], K[j][idx], rtol=0, atol=1e-12)
    L, piv, rank = greedy_pivots(K, 60)
    # long lengthscales: the residual runs out (RESIDUAL_FLOOR) before N pivots, and what is left is rounding
    assert int(rank.max()) <= 60
    torch.testing.assert_close(L @ L.mT, K, rtol=0, atol=1e-10)


def test_truncation_at_every_pivot_is_the_exact_mean():
    pred = _gp(n=40, lengthscale=0.3).predictor()  # short lengthscale: full numerical rank
    K = pred.train_kernel()
    L, piv, rank = greedy_pivots(K, 40)
    assert bool((rank == 40).all())
    centres, weights = _truncated(pred.train_scaled, pred.alpha, L, piv, rank, 40)
    # Z = X (permuted): beta = K^-1 K alpha = alpha, in pivot order
    torch.testing.assert_close(weights, torch.gather(pred.alpha, 1, piv), rtol=1e-6, atol=1e-8)
    torch.testing.assert_close(centres, torch.gather(pred.train_scaled, 1, piv.unsqueeze(-1).expand(-1, -1, 3)))


def test_reduced_mean_is_within_tolerance_on_fresh_points_and_leaves_the_variance_alone():
    pred = _gp(lengthscale=6.0).predictor()  # ~5 input standard deviations: rank 128 of 300 at 1e-6
    g = torch.Generator().manual_seed(7)
    q = torch.rand(500, 3, generator=g, dtype=torch.float64) * 4 - 2
    mean0, var0 = pred(q)
    _, jac0 = pred.mean_and_jacobian(q)
    info = pred.use_reduced_mean(max_error=1e-6)
    assert info["rank"] < 300 and info["max_error"] <= 1e-6
    mean1, var1 = pred(q)
    _, jac1 = pred.mean_and_jacobian(q)
    y_std = pred.y_std
    assert float(((mean1 - mean0) / y_std).abs().max()) < 5e-6  # fresh points in the same box
    assert bool((var1 == var0).all())  # the variance keeps the full training set
    assert float((jac1 - jac0).abs().max()) < 1e-4 * float(jac0.abs().max())
    # graph and no-graph paths are the same reduced function
    qr = q[:20].clone().requires_grad_(True)
    mean_g = pred.mean(qr)
    torch.testing.assert_close(mean_g.detach(), mean1[:20], rtol=0, atol=1e-12)
    grad = torch.autograd.grad(mean_g[:, 0].sum(), qr)[0]
    torch.testing.assert_close(grad, jac1[:20, 0], rtol=0, atol=1e-10)
    assert torch.autograd.gradcheck(lambda z: pred.mean(z), (q[:4].clone().requires_grad_(True),))
    pred.use_exact_mean()
    assert bool((pred(q)[0] == mean0).all())


def test_a_nearly_constant_kernel_stops_at_its_numerical_rank():
    pred = _gp(n=200, lengthscale=300.0).predictor()  # lengthscales 100x the data: K is rank ~10 numerically
    info = pred.use_reduced_mean(max_error=1e-5)
    assert info["rank"] <= 32 and info["max_error"] <= 1e-5
    assert bool(torch.isfinite(pred.mean_weights).all())
