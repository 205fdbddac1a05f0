"""Low-rank GP variance: within its measured tolerance of the exact variance, differentiable, opt-in."""

import torch

from gpbal.gp import TrainedGP


def test_lowrank_variance_matches_exact_on_the_data_region():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(400, 3, generator=g) * 4 - 2
    y = torch.sin(x[:, :1]) * torch.cos(x[:, 1:2]) + 0.3 * x[:, 2:3] + 0.05 * torch.randn(400, 1, generator=g)
    gp = TrainedGP.from_hyperparameters(x, y, ["a", "b", "c"], ["y"], [1.2, 1.2, 3.0], 1.0, 0.01)
    pred = gp.predictor()
    q = torch.rand(500, 3, generator=g) * 4 - 2
    mean0, var0 = pred(q)
    info = pred.use_lowrank_variance(max_rel_error=1e-3)
    assert info["rank"] < 400 and info["max_rel_error"] <= 1e-3
    mean1, var1 = pred(q)
    # the mean is untouched (to rounding: the fused query reads the kernel block once for mean and variance)
    torch.testing.assert_close(mean0, mean1, rtol=0, atol=1e-13)
    assert float(((var1 - var0).abs() / var0).max()) < 5e-3  # fresh points in the same box
    qr = q[:5].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda z: pred(z)[1], (qr,))
