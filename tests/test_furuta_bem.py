"""The Furuta EIC's balance equilibrium: the unique root on (-pi/2, pi/2), everywhere on a wide grid."""

import math

import pytest
import torch

from gpbal.robots import make_robot
from gpbal.robots.furuta import G


def residual(model, x, z, a):
    p = model.p
    return p.l_r * z * torch.cos(a) + 0.5 * p.l_p * torch.sin(a) * torch.cos(a) * x[:, 1] ** 2 + G * torch.sin(a)


def test_bem_finds_the_root_on_the_whole_grid():
    model = make_robot("furuta").nominal
    zz, ww = torch.meshgrid(torch.linspace(-60, 60, 61), torch.linspace(-15, 15, 121), indexing="ij")
    x = torch.zeros(zz.numel(), 4)
    x[:, 1] = ww.flatten()
    z = zz.reshape(-1, 1)
    a = model.bem(x, z)[0][:, 0]
    assert a.abs().max() < math.pi / 2
    assert residual(model, x, z[:, 0], a).abs().max() < 1e-9
    # the old 4-step clamped Newton returned +1.2 here
    a0 = model.bem(torch.tensor([[0.0, 14.0, 0.0, 0.0]]), torch.tensor([[-52.0]]))[0]
    assert float(a0) == pytest.approx(0.263, abs=1e-3)


def test_bem_is_exact_without_theta_dot_and_nan_in_nan_out():
    model = make_robot("furuta").nominal
    z = torch.tensor([[-3.0], [0.0], [7.0]])
    a = model.bem(torch.zeros(3, 4), z)[0][:, 0]
    assert torch.allclose(a, torch.atan(-model.p.l_r * z[:, 0] / G), atol=1e-14)
    nan = model.bem(torch.tensor([[0.0, math.nan, 0.0, 0.0]]), torch.tensor([[1.0]]))[0]
    assert torch.isnan(nan).all()


def test_bem_reports_non_convergence(monkeypatch):
    import gpbal.robots.furuta as furuta

    monkeypatch.setattr(furuta, "BEM_MAX_ITER", 1)
    with pytest.raises(RuntimeError, match="bem did not converge"):
        make_robot("furuta").nominal.bem(torch.tensor([[0.0, 14.0, 0.0, 0.0]]), torch.tensor([[-52.0]]))
