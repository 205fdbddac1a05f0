"""The MPC's cost as blocks (gpbal/control/cost_terms.py): each block's value is ``r^T W r`` of its residual, and the
linearised pass's gradient and Gauss-Newton matrix, assembled from the blocks' structured Jacobians, equal
autograd's gradient of the same blocks and ``2 sum J^T W J`` with ``J`` autograd's Jacobian of their residuals."""

from __future__ import annotations

import pytest
import torch

from gpbal.control.mpc import GPMPC
from gpbal.robots.bikebot import Bikebot
from tests.test_extending import InputRate
from tests.test_mpc import DT, _bikebot_like_model, settings


def _problem(bounds: bool, blocks: tuple = ()):
    robot = Bikebot()
    kw = dict(horizon=6, q1=(100.0, 100.0, 10.0, 10.0), q3=(100.0, 100.0, 10.0, 10.0), nu=3.0, covariance=True,
              gradient="linearised", solver="gauss_newton", cost_blocks=blocks)
    if bounds:  # every soft bound active somewhere at the test point
        kw.update(alpha_d_max=0.01, input_bound=0.3, data_bound=0.5)
    mpc = GPMPC(_bikebot_like_model(), settings(**kw), DT, terminal_frame=robot.error_frame, u_low=robot.u_low,
                u_high=robot.u_high)
    mpc.set_terminal(torch.tensor([0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
    g = torch.Generator().manual_seed(4)
    th = torch.cat([0.1 * torch.randn(3, 2, generator=g), 1.5 + 0.1 * torch.randn(3, 2, generator=g)], 1)
    al = 0.05 * torch.randn(3, 2, generator=g)
    ref = th[:, None] + 0.05 * torch.randn(3, 8, 4, generator=g)
    x = 1.5 * torch.randn(3, 14, generator=g)
    return mpc, x, (th, al, al + 0.02, ref)


def _residuals(mpc: GPMPC, x: torch.Tensor, args) -> dict:
    """Each square block's ``(r, W)`` at decisions ``x``, through the autograd rollout."""
    th, al, adk, ref = args
    dec = x.reshape(x.shape[0], -1, mpc.m)
    theta, _, ad = mpc.pred.rollout(dec, th, adk, with_cov=False)
    ctx = mpc.problem.context(dec, theta, ad, th, al, adk, ref)
    out = {name: b.residual(ctx) for name, b in mpc.problem.blocks.items()}
    return {name: rw for name, rw in out.items() if rw is not None}


def _weighted(r: torch.Tensor, W) -> torch.Tensor:
    """``W r`` for a diagonal (vector), full (matrix) or scalar weight."""
    if not isinstance(W, torch.Tensor):
        return W * r
    return r * W if W.dim() == 1 else r @ W


@pytest.mark.parametrize("bounds", [False, True])
def test_each_block_value_is_its_weighted_square(bounds):
    """The cost is the sum of its blocks' values, and a square block's value is ``r^T W r`` of its residual."""
    mpc, x, args = _problem(bounds, blocks=(InputRate(weight=7.0),))
    res = _residuals(mpc, x, args)
    assert {"tracking", "profile", "effort", "terminal", "start", "profile_bound", "outside.0"} <= set(res)
    if bounds:
        assert {"decision_bound", "input_bound"} <= set(res)
        assert all(float(res[k][0].abs().sum()) > 0 for k in ("profile_bound", "decision_bound", "input_bound"))
    with torch.no_grad():
        value = mpc.gauss_newton_terms(x, *args)[0]
    squares = sum((r * _weighted(r, W)).sum(1) for r, W in res.values())
    variance = mpc.problem.blocks["variance"].value(_context(mpc, x, args))
    torch.testing.assert_close(value, squares + variance, rtol=1e-13, atol=0)


def _context(mpc, x, args):
    th, al, adk, ref = args
    dec = x.reshape(x.shape[0], -1, mpc.m)
    theta, _, ad = mpc.pred.rollout(dec, th, adk, with_cov=False)
    return mpc.problem.context(dec, theta, ad, th, al, adk, ref)


@pytest.mark.parametrize("bounds", [False, True])
def test_assembled_gradient_and_matrix_equal_autograd_of_the_blocks(bounds):
    """Gradient ``2 sum J^T W r`` (+ the variance term's) = autograd's gradient of the same blocks' values, to
    1e-10 relative; matrix ``2 sum J^T W J`` = the same sum with ``J`` autograd's Jacobian of each residual."""
    mpc, x, args = _problem(bounds, blocks=(InputRate(weight=7.0),))
    with torch.no_grad():
        _, grad, H = mpc.gauss_newton_terms(x, *args)
    xr = x.clone().requires_grad_(True)
    ctx = _context(mpc, xr, args)
    total = sum(b.value(ctx) for name, b in mpc.problem.blocks.items() if "covariance" not in name)
    (auto,) = torch.autograd.grad(total.sum(), xr)
    scale = auto.abs().max()
    assert float((grad - auto).abs().max() / scale) < 1e-10
    H_auto = torch.zeros_like(H)
    for name in _residuals(mpc, x, args):
        def r_of(flat, name=name):
            return _residuals(mpc, flat, args)[name][0]

        W = _residuals(mpc, x, args)[name][1]
        J = torch.autograd.functional.jacobian(lambda f: r_of(f).sum(0), x)  # k x B x D (rows independent)
        J = J.permute(1, 0, 2)  # B x k x D
        WJ = torch.stack([_weighted(J[..., d], W) for d in range(J.shape[-1])], -1)
        H_auto += 2.0 * J.mT @ WJ
    assert float((H - H_auto).abs().max() / H_auto.abs().max()) < 1e-10
