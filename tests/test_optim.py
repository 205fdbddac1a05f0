"""Batched L-BFGS on problems with known optima, including the badly scaled start of a warm-started MPC step."""

from __future__ import annotations

import pytest
import torch

from gpbal.control.optim import batched_lbfgs

torch.set_default_dtype(torch.float64)


def _stiff_problem(B: int = 3, D: int = 12, seed: int = 0):
    """``f_b(x) = 1e4 sum_i c_i (x_i - x*_i)^2 + sum_i (x_i - x*_i)^4`` with ``c`` from 1 to 100 per coordinate:
    gradient norm ~1e6 at the start, optimum ``x*`` (cost 0)."""
    g = torch.Generator().manual_seed(seed)
    x_star = torch.randn(B, D, generator=g)
    c = torch.logspace(0, 2, D)

    def fun(x, rows):
        e = x - x_star[rows]
        return 1e4 * (c * e * e).sum(1) + e.pow(4).sum(1)

    return fun, x_star, x_star + 1.0


def test_first_step_is_accepted_on_a_badly_scaled_problem_and_reaches_the_optimum():
    fun, x_star, x0 = _stiff_problem()
    g0 = torch.autograd.functional.jacobian(lambda x: fun(x, torch.arange(3)).sum(), x0)
    assert float(g0.norm(dim=1).min()) > 1e5  # the regime where a raw-gradient unit step is hopeless
    one = batched_lbfgs(fun, x0, max_iter=1)
    assert bool((one.iterations == 1).all())  # the first iteration is accepted for every problem
    assert bool((one.cost < fun(x0, torch.arange(3))).all())
    res = batched_lbfgs(fun, x0, max_iter=200, gtol=1e-8, ftol=0.0)
    assert torch.allclose(res.x, x_star, atol=1e-6)
    assert bool(res.converged.all())


def test_problems_of_very_different_scale_are_solved_as_if_alone():
    fun, x_star, x0 = _stiff_problem(B=2)
    scale = torch.tensor([1e-3, 1e3])

    def scaled(x, rows):
        return scale[rows] * fun(x, rows)

    both = batched_lbfgs(scaled, x0, max_iter=40)
    for b in range(2):
        alone = batched_lbfgs(lambda x, rows, b=b: scaled(x, rows + b), x0[b : b + 1], max_iter=40)
        assert torch.allclose(both.x[b], alone.x[0], rtol=1e-10, atol=1e-12)
        assert int(both.iterations[b]) == int(alone.iterations[0])


def test_line_search_shrinks_past_a_far_too_long_scale():
    # gamma0 = 1e6 proposes a step ~1e12 too long; halving alone would need ~40 trials
    fun, x_star, x0 = _stiff_problem(B=1)
    res = batched_lbfgs(fun, x0, max_iter=1, gamma0=torch.tensor([1e6]))
    assert int(res.iterations[0]) == 1 and res.rejected <= 20


def test_carried_scale_saves_line_search_trials_on_a_similar_problem():
    # near the optimum a unit-length first step overshoots; the scale of a solve from a nearby start does not
    fun, x_star, _ = _stiff_problem(B=1)
    first = batched_lbfgs(fun, x_star + 1e-3, max_iter=3)
    cold = batched_lbfgs(fun, x_star + 1.1e-3, max_iter=3)
    warm = batched_lbfgs(fun, x_star + 1.1e-3, max_iter=3, gamma0=first.gamma)
    assert warm.rejected < cold.rejected
    assert float(warm.cost[0]) <= float(cold.cost[0]) * (1 + 1e-9)


@pytest.mark.parametrize("gamma0", [torch.tensor([0.0]), torch.tensor([float("nan")]), torch.tensor([1.0, 2.0])])
def test_bad_initial_scale_is_rejected_with_its_value(gamma0):
    fun, _, x0 = _stiff_problem(B=1)
    with pytest.raises(ValueError, match="gamma0"):
        batched_lbfgs(fun, x0, gamma0=gamma0)
