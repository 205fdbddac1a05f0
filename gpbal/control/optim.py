"""Batched quasi-Newton solver for many independent problems in one tensor.

The MPC solves one problem per closed-loop run. ``torch.optim`` optimisers treat all parameters as one
problem (L-BFGS's curvature pairs and line search would couple the runs), so this module keeps a separate
L-BFGS history, step length and stopping state *per problem*: a batched solve of ``B`` problems equals ``B``
separate solves. Gradients come from autograd on the sum of the per-problem costs (the problems are
independent, so each row of the gradient is that problem's gradient).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

Objective = Callable[[Tensor], Tensor]


@dataclass
class SolveResult:
    """Per-problem outcome of :func:`batched_lbfgs`.

    Attributes:
        x: ``B x D`` solution.
        cost: ``B`` final cost.
        grad_norm: ``B`` final gradient norm.
        iterations: ``B`` iterations used.
        converged: ``B`` gradient norm below ``gtol`` (or relative decrease below ``ftol``).
    """

    x: Tensor
    cost: Tensor
    grad_norm: Tensor
    iterations: Tensor
    converged: Tensor


def _value_and_grad(fun: Objective, x: Tensor) -> tuple[Tensor, Tensor]:
    with torch.enable_grad():
        xr = x.detach().requires_grad_(True)
        f = fun(xr)
        (g,) = torch.autograd.grad(f.sum(), xr)
    return f.detach(), g.detach()


def batched_lbfgs(
    fun: Objective,
    x0: Tensor,
    max_iter: int = 30,
    history: int = 8,
    gtol: float = 1e-6,
    ftol: float = 1e-10,
    max_linesearch: int = 12,
    c1: float = 1e-4,
) -> SolveResult:
    """Minimise ``B`` independent objectives with L-BFGS and a per-problem Armijo backtracking line search.

    Args:
        fun: maps ``B x D`` to ``B`` costs; row ``b`` of the cost may depend only on row ``b`` of the input.
        x0: ``B x D`` starting point (warm start).
        max_iter: iteration budget per problem.
        history: number of curvature pairs kept.
        gtol: a problem stops once its gradient norm is below this.
        ftol: ... or once an accepted step decreases its cost by less than ``ftol * (1 + |f|)``.
        max_linesearch: halvings tried before a problem is declared stalled (it then keeps its point).
        c1: Armijo constant.

    Returns:
        :class:`SolveResult`.
    """
    if x0.dim() != 2:
        raise ValueError(f"x0 must be B x D, got shape {tuple(x0.shape)}")
    B, D = x0.shape
    x = x0.detach().clone()
    f, g = _value_and_grad(fun, x)
    S = x.new_zeros(history, B, D)
    Y = x.new_zeros(history, B, D)
    rho = x.new_zeros(history, B)
    valid = torch.zeros(history, B, dtype=torch.bool)
    gamma = torch.ones(B, dtype=x.dtype)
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
            f_try, g_try = _value_and_grad(fun, x_try)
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
    return SolveResult(x=x, cost=f, grad_norm=g.norm(dim=1), iterations=iterations, converged=converged)
