"""Batched Gauss-Newton for many independent least-squares-like problems in one tensor.

Every term of the MPC cost (33) along the mean path is a weighted sum of squares of quantities the rollout
computes (tracking errors, balance profile, inputs, the terminal error), so its Hessian is well approximated
by ``2 J^T W J`` from the rollout's linearisation: the Gauss-Newton matrix. One Gauss-Newton step then does
what many first-order or quasi-Newton steps do, and it is invariant to the scaling of the decision
variables (metres vs radians, ``q1 = 1000`` vs ``r = 1``), which is what made L-BFGS start badly on every
control step (its history is empty at each new step, so its first direction is the raw gradient).

Per iteration and per problem: one cost + gradient (autograd; the gradient is exact, including the terms
the Gauss-Newton matrix leaves out, the covariance terms ``tr(Q Sigma)`` and ``nu ||Sigma_alpha||``), one
linearisation pass for the matrix, a ``D x D`` Cholesky solve, and a backtracking line search on the cost
alone (no gradient), which accepts the full step almost always. A problem stops when the predicted decrease
``-g^T d / 2`` (the Newton decrement) or the gradient norm is small, before paying for the line search.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from gpbal.control.optim import Objective, SolveResult, _evaluate, _value_and_grad

#: ``curvature(x, rows)``: ``B' x D x D`` positive semi-definite Hessian approximations at the ``B' x D`` points
Curvature = Callable[[Tensor, Tensor], Tensor]


def _costs(fun: Objective, x: Tensor, rows: Tensor) -> Tensor:
    with torch.no_grad():
        return fun(x[rows], rows)


def batched_gauss_newton(
    fun: Objective,
    curvature: Curvature,
    x0: Tensor,
    max_iter: int = 10,
    gtol: float = 1e-6,
    ftol: float = 1e-10,
    max_linesearch: int = 12,
    c1: float = 1e-4,
    damping: float = 1e-9,
) -> SolveResult:
    """Minimise ``B`` independent objectives with damped Gauss-Newton steps and an Armijo line search.

    Args:
        fun: ``fun(x, rows)`` maps ``B' x D`` points of the problems ``rows`` to their ``B'`` costs (row ``b`` of
            the cost depends only on row ``b`` of the input).
        curvature: ``curvature(x, rows)`` -> ``B' x D x D`` PSD approximation of the Hessian of ``fun``.
        x0: ``B x D`` starting point (warm start).
        max_iter: iteration budget per problem.
        gtol: a problem stops once its gradient norm is below this.
        ftol: ... or once its predicted (Newton-decrement) or accepted decrease is below ``ftol * (1 + |f|)``.
        max_linesearch: halvings tried before a problem is declared stalled (it keeps its point).
        c1: Armijo constant.
        damping: Levenberg-Marquardt term ``damping * mean(diag)`` added to each matrix, so that a matrix that
            is only semi-definite still gives a descent direction.

    Returns:
        :class:`~gpbal.control.optim.SolveResult`; ``evaluations`` counts the rows of cost + gradient calls
        and of cost-only line-search calls.
    """
    if x0.dim() != 2:
        raise ValueError(f"x0 must be B x D, got shape {tuple(x0.shape)}")
    B, D = x0.shape
    x = x0.detach().clone()
    f, g = _value_and_grad(fun, x, torch.arange(B))
    evaluations = B
    active = g.norm(dim=1) > gtol
    converged = ~active
    iterations = torch.zeros(B, dtype=torch.long)
    eye = torch.eye(D, dtype=x.dtype)
    for _ in range(max_iter):
        rows = active.nonzero().squeeze(1)
        if not rows.numel():
            break
        with torch.no_grad():
            Hm = curvature(x[rows], rows)
        Hm = 0.5 * (Hm + Hm.mT)
        scale = Hm.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(1e-12)
        chol, info = torch.linalg.cholesky_ex(Hm + (damping * scale)[:, None, None] * eye)
        d = torch.zeros_like(x)
        ok_chol = info == 0
        d_rows = -g[rows]  # a failed factorisation falls back to steepest descent
        if ok_chol.any():
            d_rows[ok_chol] = -torch.cholesky_solve(g[rows][ok_chol].unsqueeze(-1), chol[ok_chol]).squeeze(-1)
        d[rows] = d_rows
        slope = (g * d).sum(1)
        # Newton decrement: the quadratic model's predicted decrease; tiny means converged, no line search needed
        done_early = active & (-0.5 * slope <= ftol * (1 + f.abs()))
        converged = converged | done_early
        active = active & ~done_early
        step = active.to(x.dtype)
        pending = active.clone()
        x_new = x.clone()
        f_new = f.clone()
        for _ in range(max_linesearch):
            rows = pending.nonzero().squeeze(1)
            if not rows.numel():
                break
            x_try = x + step[:, None] * d
            f_try = f.clone()
            f_try[rows] = _costs(fun, x_try, rows)
            evaluations += int(rows.numel())
            ok = pending & torch.isfinite(f_try) & (f_try <= f + c1 * step * slope)
            x_new = torch.where(ok[:, None], x_try, x_new)
            f_new = torch.where(ok, f_try, f_new)
            pending = pending & ~ok
            step = torch.where(pending, 0.5 * step, step)
        moved = active & ~pending
        stalled = active & pending
        small_decrease = moved & ((f - f_new) <= ftol * (1 + f.abs()))
        f_moved, g_moved, n_rows = _evaluate(fun, x_new, moved, True, f, g)
        evaluations += n_rows
        x = torch.where(moved[:, None], x_new, x)
        f, g = torch.where(moved, f_moved, f), torch.where(moved[:, None], g_moved, g)
        iterations = iterations + moved.long()
        done = moved & ((g.norm(dim=1) <= gtol) | small_decrease)
        converged = converged | done
        active = active & ~done & ~stalled
    return SolveResult(x=x, cost=f, grad_norm=g.norm(dim=1), iterations=iterations, converged=converged,
                       evaluations=evaluations)
