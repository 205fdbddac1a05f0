"""The benchmarks' flop accounting and the CasADi formulation of the MPC (tiny problems, fast)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from flops import (  # noqa: E402
    GPShape,
    count_flops,
    dispatch_overhead,
    flop_counter_mode_dense,
    gemm_peak,
    mpc_cost_flops,
    summarise,
)

from gpbal.control.models import GPControlModel  # noqa: E402
from gpbal.control.mpc import GPMPC, MPCSettings  # noqa: E402
from gpbal.gp import TrainedGP  # noqa: E402

NAMES = ["theta", "theta_dot", "alpha", "alpha_dot", "alpha_ddot"]  # Furuta z columns (m = n = 1)
N, B, H = 64, 3, 4


@pytest.fixture
def model(float64) -> GPControlModel:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(N, 4, generator=g)
    y = torch.sin(x[:, :1]) + 0.1 * torch.randn(N, 1, generator=g)
    gt = TrainedGP.from_hyperparameters(x, y, NAMES[1:], ["theta_ddot"], torch.ones(4), 1.0, 0.05)
    ga = TrainedGP.from_hyperparameters(x, 0.5 * y, NAMES[1:], ["kappa_alpha"], torch.ones(4), 1.0, 0.05)
    return GPControlModel(gt.predictor(), ga.predictor(), NAMES, 1, 1)


def problem(seed: int = 1) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    theta, alpha = 0.1 * torch.randn(B, 2, generator=g), 0.1 * torch.randn(B, 2, generator=g)
    ref = 0.1 * torch.randn(B, H + 2, 2, generator=g)
    return theta, alpha, ref, 0.5 * torch.randn(B, H + 1, generator=g)


def make(model: GPControlModel, **kw) -> GPMPC:
    mpc = GPMPC(model, MPCSettings(horizon=H, **kw), 0.02)
    mpc.set_terminal(torch.zeros(5))
    return mpc


def value_and_grad(mpc: GPMPC, dec, theta, alpha, ref):
    x = dec.clone().requires_grad_(True)
    f = mpc.cost(x, theta, alpha, alpha, ref)
    return torch.autograd.grad(f.sum(), x)


def test_counter_hand_count(float64):
    a, b = torch.randn(3, 4), torch.randn(4, 5)
    L = torch.eye(6) + torch.tril(torch.randn(6, 6), -1)
    rhs = torch.randn(2, 6, 7)
    c = count_flops(lambda: (a @ b, torch.linalg.solve_triangular(L, rhs, upper=False), torch.exp(a), a.sum()))
    assert c.gemm == 2 * 3 * 4 * 5
    assert c.trsm == 2 * 6 * 6 * 7  # batch 2, N^2 K
    assert c.elementwise == 12 and c.reduction == 12


@pytest.mark.parametrize("lowrank", [False, True])
def test_analytic_matches_measured(model, lowrank):
    """Default MPC (covariance, nu-term): analytic vs the executed count, forward and backward."""
    if lowrank:
        for gp in (model.gp_theta, model.gp_alpha):
            gp.use_lowrank_variance(1e-2, n_check=200)
    mpc = make(model)
    theta, alpha, ref, dec = problem()
    with torch.enable_grad():
        x = dec.clone().requires_grad_(True)
        fwd = count_flops(lambda: mpc.cost(x, theta, alpha, alpha, ref))
    both = count_flops(lambda: value_and_grad(mpc, dec, theta, alpha, ref))
    # PyTorch's FlopCounterMode (plus a triangular-solve formula) agrees with our counter on the dense ops
    assert flop_counter_mode_dense(lambda: value_and_grad(mpc, dec, theta, alpha, ref)) == both.dense
    a = mpc_cost_flops(GPShape.of(model.gp_theta), GPShape.of(model.gp_alpha), B, H, 1, 1)
    s = summarise(a)
    if not lowrank:  # one N x N triangular solve per query, forward and backward: exactly (H+1) B + B (nu)
        assert fwd.trsm == a["forward"]["gp_variance"]["dense"] == ((H + 1) * B + B) * N * N
        assert both.trsm - fwd.trsm == fwd.trsm
    assert fwd.dense == pytest.approx(s["forward_dense"], rel=0.02)
    assert both.dense - fwd.dense == pytest.approx(s["backward_dense"], rel=0.02)
    assert fwd.total == pytest.approx(s["forward_total"], rel=0.05)
    assert both.total - fwd.total == pytest.approx(s["backward_total"], rel=0.15)


def test_gemm_peak_runs():
    r = gemm_peak(torch.float32, 1, n=64, repeats=2)
    assert r["gflops_median"] > 0 and r["threads"] == 1


def test_counter_counts_every_operation_views_too(float64):
    a, b = torch.randn(3, 4), torch.randn(4, 3)
    c = count_flops(lambda: (a.T, a.narrow(1, 0, 2), torch.mm(a, b), a.exp()))
    assert c.ops == 4  # transpose, slice, mm, exp: the two views carry no flops but cost a dispatch each
    assert c.calls["mm"] == 1 and c.calls["exp"] == 1


def test_dispatch_overhead_reports_its_spread():
    r = dispatch_overhead(ops=20, bursts=3)
    assert 0 < r["us_min"] <= r["us_median"] <= r["us_max"] and r["bursts"] == 3


def test_casadi_cost_equals_ours(model):
    pytest.importorskip("casadi")
    from casadi_mpc import CasadiMPC

    mpc = make(model, covariance=False, nu=0.0)
    cas = CasadiMPC(mpc)
    theta, alpha, ref, dec = problem()
    ours = mpc.cost(dec, theta, alpha, alpha, ref)
    for b in range(B):
        assert cas.cost(dec[b].numpy(), theta[b], alpha[b], ref[b]) == pytest.approx(float(ours[b]), rel=1e-8)
    # a decision past the soft bound |alpha_d1| <= alpha_d_max exercises the penalty in both
    big = torch.full((1, H + 1), 40.0)
    assert cas.cost(big[0].numpy(), theta[0], alpha[0], ref[0]) == pytest.approx(
        float(mpc.cost(big, theta[:1], alpha[:1], alpha[:1], ref[:1])), rel=1e-8)
    r = cas.solve(theta[0], alpha[0], ref[0])
    assert r["success"]
    x = torch.as_tensor(r["x"])[None]
    at_ipopt = float(mpc.cost(x, theta[:1], alpha[:1], alpha[:1], ref[:1]))
    assert r["cost"] == pytest.approx(at_ipopt, rel=1e-8)
    assert at_ipopt <= float(ours[0])
