"""Batched quasi-Newton solver for many independent problems in one tensor.

The MPC solves one problem per closed-loop run. ``torch.optim`` optimisers treat all parameters as one
problem (L-BFGS's curvature pairs and line search would couple the runs), so this module keeps a separate
L-BFGS history, step length and stopping state *per problem*: a batched solve of ``B`` problems equals ``B``
separate solves. Gradients come from autograd on the sum of the per-problem costs (the problems are
independent, so each row of the gradient is that problem's gradient).

Problems that have converged, stalled, or already accepted their line-search step are not evaluated again:
the objective is called on the rows still in play only (``compact=True``), so the closed loop pays for the
hard problems, not for the whole batch at every backtracking step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

#: ``fun(x, rows)``: costs (``B'``) of the ``B' x D`` points ``x``, which belong to problems ``rows`` (``B'`` indices)
Objective = Callable[[Tensor, Tensor], Tensor]


@dataclass
class SolveResult:
    """Per-problem outcome of :func:`batched_lbfgs`.

    Attributes:
        x: ``B x D`` solution.
        cost: ``B`` final cost.
        grad_norm: ``B`` final gradient norm.
        iterations: ``B`` iterations used.
        converged: ``B`` gradient norm below ``gtol`` (or relative decrease below ``ftol``).
        evaluations: total rows the objective was evaluated on (all problems, all calls).
    """

    x: Tensor
    cost: Tensor
    grad_norm: Tensor
    iterations: Tensor
    converged: Tensor
    evaluations: int = 0


def _value_and_grad(fun: Objective, x: Tensor, rows: Tensor) -> tuple[Tensor, Tensor]:
    with torch.enable_grad():
        xr = x.detach().requires_grad_(True)
        f = fun(xr, rows)
        (g,) = torch.autograd.grad(f.sum(), xr)
    return f.detach(), g.detach()


def _evaluate(fun: Objective, x: Tensor, mask: Tensor, compact: bool, f: Tensor,
              g: Tensor) -> tuple[Tensor, Tensor, int]:
    """Cost, gradient and rows evaluated at ``x`` for the problems in ``mask`` (``B``); with ``compact`` the other
    rows keep ``f``, ``g`` (copies), without it the whole batch is evaluated."""
    if not compact:
        return (*_value_and_grad(fun, x, torch.arange(x.shape[0])), x.shape[0])
    rows = mask.nonzero().squeeze(1)
    f, g = f.clone(), g.clone()
    if rows.numel():
        f[rows], g[rows] = _value_and_grad(fun, x[rows], rows)
    return f, g, int(rows.numel())


def batched_lbfgs(
    fun: Objective,
    x0: Tensor,
    max_iter: int = 30,
    history: int = 8,
    gtol: float = 1e-6,
    ftol: float = 1e-10,
    max_linesearch: int = 12,
    c1: float = 1e-4,
    compact: bool = True,
) -> SolveResult:
    """Minimise ``B`` independent objectives with L-BFGS and a per-problem Armijo backtracking line search.

    Args:
        fun: ``fun(x, rows)`` maps ``B' x D`` points of the problems ``rows`` to their ``B'`` costs; row ``b`` of
            the cost may depend only on row ``b`` of the input.
        x0: ``B x D`` starting point (warm start).
        max_iter: iteration budget per problem.
        history: number of curvature pairs kept.
        gtol: a problem stops once its gradient norm is below this.
        ftol: ... or once an accepted step decreases its cost by less than ``ftol * (1 + |f|)``.
        max_linesearch: halvings tried before a problem is declared stalled (it then keeps its point).
        c1: Armijo constant.
        compact: evaluate only the problems still in play; ``False`` always passes the whole batch (fixed shapes,
            for a compiled objective).

    Returns:
        :class:`SolveResult`.
    """
    if x0.dim() != 2:
        raise ValueError(f"x0 must be B x D, got shape {tuple(x0.shape)}")
    B, D = x0.shape
    x = x0.detach().clone()
    f, g = _value_and_grad(fun, x, torch.arange(B))
    S = x.new_zeros(history, B, D)
    Y = x.new_zeros(history, B, D)
    rho = x.new_zeros(history, B)
    valid = torch.zeros(history, B, dtype=torch.bool)
    gamma = torch.ones(B, dtype=x.dtype)
    evaluations = B
    active = g.norm(dim=1) > gtol
    converged = ~active
    iterations = torch.zeros(B, dtype=torch.long)
    n_stored = 0
    for _ in range(max_iter):
        if not active.any():
            break
        # Two-loop recursion; slots ordered newest -> oldest, invalid slots contribute nothing.
        order = [(n_stored - 1 - j) % history for j in range(min(n_stored, history))]
        q = g.clone()
        alphas = []
        for j in order:
            a = torch.where(valid[j], rho[j] * (S[j] * q).sum(1), 0.0)
            q = q - a[:, None] * Y[j]
            alphas.append(a)
        r = gamma[:, None] * q
        for j, a in zip(reversed(order), reversed(alphas), strict=True):
            b = torch.where(valid[j], rho[j] * (Y[j] * r).sum(1), 0.0)
            r = r + S[j] * (a - b)[:, None]
        d = -r
        slope = (g * d).sum(1)
        not_descent = slope >= 0
        d = torch.where(not_descent[:, None], -g, d)
        slope = torch.where(not_descent, -(g * g).sum(1), slope)
        valid &= ~not_descent[None, :]  # a bad direction means the history is stale

        step = torch.where(active, torch.ones_like(f), torch.zeros_like(f))
        accepted = ~active
        x_new, f_new, g_new = x.clone(), f.clone(), g.clone()
        for _ in range(max_linesearch):
            x_try = x + step[:, None] * d
            f_try, g_try, n_rows = _evaluate(fun, x_try, ~accepted, compact, f, g)
            evaluations += n_rows
            ok = (~accepted) & torch.isfinite(f_try) & (f_try <= f + c1 * step * slope)
            x_new = torch.where(ok[:, None], x_try, x_new)
            f_new = torch.where(ok, f_try, f_new)
            g_new = torch.where(ok[:, None], g_try, g_new)
            accepted = accepted | ok
            if accepted.all():
                break
            step = torch.where(accepted, step, 0.5 * step)
        stalled = active & ~accepted
        moved = active & accepted
        s, y = x_new - x, g_new - g
        sy = (s * y).sum(1)
        store = moved & (sy > 1e-12 * (s.norm(dim=1) * y.norm(dim=1) + 1e-300))
        slot = n_stored % history
        S[slot] = torch.where(store[:, None], s, 0.0)
        Y[slot] = torch.where(store[:, None], y, 0.0)
        rho[slot] = torch.where(store, 1.0 / torch.where(store, sy, 1.0), 0.0)
        valid[slot] = store
        gamma = torch.where(store, sy / (y * y).sum(1).clamp_min(1e-300), gamma)
        n_stored += 1
        iterations = iterations + moved.long()
        small_decrease = moved & ((f - f_new) <= ftol * (1 + f.abs()))
        x, f, g = x_new, f_new, g_new
        done = moved & ((g.norm(dim=1) <= gtol) | small_decrease)
        converged = converged | done
        active = active & ~done & ~stalled
    return SolveResult(x=x, cost=f, grad_norm=g.norm(dim=1), iterations=iterations, converged=converged,
                       evaluations=evaluations)
