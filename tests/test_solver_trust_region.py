"""The Gauss-Newton solver's trust region (``trust_radius``) on problems with known minimisers."""

from __future__ import annotations

import math

import pytest
import torch

from gpbal.control.newton import batched_gauss_newton

torch.set_default_dtype(torch.float64)


def _quadratic(B: int = 2, D: int = 3, seed: int = 0):
    """``f_b(x) = (x - x*_b)^T A (x - x*_b)`` with a fixed SPD ``A`` whose scales differ by 1e4, its exact
    Hessian ``2A`` as the curvature, minimiser ``x*``."""
    g = torch.Generator().manual_seed(seed)
    Q, _ = torch.linalg.qr(torch.randn(D, D, generator=g))
    A = Q @ torch.diag(torch.logspace(-2, 2, D)) @ Q.T
    x_star = torch.randn(B, D, generator=g)

    def fun(x, rows):
        e = x - x_star[rows]
        return ((e @ A) * e).sum(1)

    def curvature(x, rows):
        return (2 * A).expand(x.shape[0], D, D)

    return fun, curvature, x_star


def test_without_a_radius_one_step_reaches_the_minimiser():
    fun, curvature, x_star = _quadratic()
    x0 = x_star + torch.tensor([[5.0, -2.0, 0.5], [-1.0, 3.0, 0.25]])
    res = batched_gauss_newton(fun, curvature, x0, max_iter=1, damping=0.0)
    assert torch.allclose(res.x, x_star, atol=1e-10)


def test_radius_caps_every_decision_and_walks_to_the_minimiser_along_the_newton_direction():
    # From x0 = x* + e the Newton step is -e; with radius 1 and |e|_inf = 5 each iteration moves e / 5 (the
    # first step shortened, each accepted point a fifth of the way), so after k < 5 iterations the point is
    # x0 - k e / 5, and the fifth reaches x* exactly.
    fun, curvature, x_star = _quadratic(B=1)
    e = torch.tensor([[5.0, -2.0, 0.5]])
    x0 = x_star + e
    for k in range(1, 5):
        res = batched_gauss_newton(fun, curvature, x0, max_iter=k, damping=0.0, trust_radius=1.0)
        assert torch.allclose(res.x, x0 - k * e / 5, atol=1e-10)
        assert float((res.x - x0).abs().amax()) == pytest.approx(k * 1.0)
        assert int(res.iterations[0]) == k and res.rejected == 0
    res = batched_gauss_newton(fun, curvature, x0, max_iter=5, damping=0.0, trust_radius=1.0)
    assert torch.allclose(res.x, x_star, atol=1e-10)


def test_radius_applies_per_problem():
    # a problem whose Newton step is within the radius takes it whole; the other is shortened
    fun, curvature, x_star = _quadratic(B=2)
    e = torch.tensor([[0.5, -0.2, 0.1], [4.0, 1.0, -2.0]])
    res = batched_gauss_newton(fun, curvature, x_star + e, max_iter=1, damping=0.0, trust_radius=1.0)
    assert torch.allclose(res.x[0], x_star[0], atol=1e-10)
    assert torch.allclose(res.x[1], x_star[1] + 0.75 * e[1], atol=1e-10)


@pytest.mark.parametrize("radius", [0.0, -1.0, math.nan])
def test_bad_radius_is_rejected_with_its_value(radius):
    fun, curvature, x_star = _quadratic(B=1)
    with pytest.raises(ValueError, match="trust_radius"):
        batched_gauss_newton(fun, curvature, x_star + 1.0, trust_radius=radius)


def _quartic(B: int = 1):
    """``f(x) = |x - x*|^2 + 10 sum (x - x*)^4`` with only the quadratic part's curvature ``2I``: far from ``x*``
    the Gauss-Newton step overshoots and needs damping before the Armijo test passes."""
    x_star = torch.linspace(-1.0, 1.0, 4).expand(B, 4)

    def fun(x, rows):
        e = x - x_star[rows]
        return (e * e).sum(1) + 10 * e.pow(4).sum(1)

    def curvature(x, rows):
        return 2 * torch.eye(4).expand(x.shape[0], 4, 4)

    return fun, curvature, x_star


def test_carried_damping_saves_the_rejected_trials_of_a_similar_next_solve():
    fun, curvature, x_star = _quartic()
    first = batched_gauss_newton(fun, curvature, x_star + 3.0, max_iter=1)
    assert first.rejected >= 3 and float(first.damping[0]) > 1e-3  # the overshoot needed damping
    cold = batched_gauss_newton(fun, curvature, x_star + 2.9, max_iter=1)
    warm = batched_gauss_newton(fun, curvature, x_star + 2.9, max_iter=1, damping0=first.damping)
    assert warm.rejected < cold.rejected
    assert bool((warm.cost < fun(x_star + 2.9, torch.arange(1))).all())
    # without damping0 every problem starts from the floor: the default is unchanged
    again = batched_gauss_newton(fun, curvature, x_star + 2.9, max_iter=1, damping0=torch.tensor([0.0]))
    assert torch.equal(again.x, cold.x) and again.rejected == cold.rejected


def test_bad_starting_damping_is_rejected_with_its_value():
    fun, curvature, x_star = _quartic()
    with pytest.raises(ValueError, match="damping0"):
        batched_gauss_newton(fun, curvature, x_star + 1.0, damping0=torch.tensor([1.0, 2.0]))


def test_a_stalled_problems_damping_does_not_freeze_the_next_solve():
    # A problem that stalled ends with lam ~1e8. Carried over as it is, the next solve's step would be ~1e-8 of
    # the Gauss-Newton one and its predicted decrease tiny, so the solver would call the problem converged
    # without moving (in closed loop: no iteration for the rest of the run). The start is clipped to
    # MAX_START_DAMPING = 1 and convergence is judged on the undamped model: on a diagonal quadratic
    # (curvature = its own diagonal) the damped step (H + 1 * diag H)^-1 g is exactly half the Newton step.
    D = 4
    c = torch.logspace(-1, 2, D)
    x_star = torch.zeros(1, D)

    def fun(x, rows):
        return (c * x * x).sum(1)

    def curvature(x, rows):
        return torch.diag(2 * c).expand(x.shape[0], D, D)

    e = torch.ones(1, D)
    res = batched_gauss_newton(fun, curvature, x_star + e, max_iter=1, damping=0.0, ftol=1e-10,
                               damping0=torch.tensor([1e8]))
    assert int(res.iterations[0]) == 1 and not bool(res.converged[0])
    assert torch.allclose(res.x, x_star + e / 2, atol=1e-12)


@pytest.mark.parametrize("trials", [2, 3, 5])
def test_dampings_tried_together_take_the_one_at_a_time_steps(trials):
    # the quartic's overshoot needs several rejected trials per iteration: trying the next dampings of the
    # rule in one call must accept, per problem, the step the one-at-a-time rule accepts
    fun, curvature, x_star = _quartic(B=3)
    x0 = x_star + torch.tensor([[3.0], [0.3], [1.5]])
    seq = batched_gauss_newton(fun, curvature, x0, max_iter=4)
    calls = []

    def counted(x, rows):
        if not torch.is_grad_enabled():  # a trial call (the gradient evaluations are one row per problem)
            calls.append(len(rows))
        return fun(x, rows)

    together = batched_gauss_newton(counted, curvature, x0, max_iter=4, trials=trials)
    assert seq.rejected >= 3
    assert torch.equal(together.x, seq.x) and torch.equal(together.cost, seq.cost)
    assert torch.equal(together.damping, seq.damping) and together.rejected == seq.rejected
    assert together.evaluations >= seq.evaluations  # the trials after the accepted one are evaluated too
    assert max(calls) == trials * 3  # a call holding every problem's trials (after the first rejections)


def test_several_trials_need_compact_evaluation():
    fun, curvature, x_star = _quartic()
    with pytest.raises(ValueError, match="trials"):
        batched_gauss_newton(fun, curvature, x_star + 1.0, trials=2, compact=False)
