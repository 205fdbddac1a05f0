"""Batched quasi-Newton solver for many independent problems in one tensor.

The MPC solves one problem per closed-loop run. ``torch.optim`` optimisers treat all parameters as one
problem (L-BFGS's curvature pairs and line search would couple the runs), so this module keeps a separate
L-BFGS history, step length and stopping state *per problem*: a batched solve of ``B`` problems equals ``B``
separate solves. Gradients come from autograd on the sum of the per-problem costs (the problems are
independent, so each row of the gradient is that problem's gradient).

Problems that have converged, stalled, or already accepted their line-search step are not evaluated again:
the objective is called on the rows still in play only (``compact=True``), so the closed loop pays for the
hard problems, not for the whole batch at every backtracking step.

Scale. A warm-started MPC solve begins with an empty history, so its first direction is the gradient. The
MPC's gradient has norm ~1e4 (``q1 = 1000`` on radians), and the raw gradient at unit step length moved the
decisions by ~1e4 rad/s^2: twelve halvings never got it accepted, and on a noisy N = 200 Furuta model the
solver took zero iterations on 99 % of control steps. Two things fix that: without curvature information the
first trial step has unit *length* (the direction is ``-g / ||g||``, as in ``torch.optim.LBFGS``), or the
caller passes the previous solve's scale ``gamma`` (:attr:`SolveResult.gamma`), and the backtracking step is
the minimiser of the quadratic through ``f(0)``, ``f'(0)`` and the rejected trial, safeguarded to
``[0.1, 0.5]`` of the rejected step, so a line search shrinks by up to 1e-20 within its budget instead of
``2^-12``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from gpbal.control.solver_settings import LBFGSSettings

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
        gamma: ``B`` initial inverse-Hessian scale ``s^T y / y^T y`` of the last stored pair (``1 / ||g0||`` if
            none was stored): pass it as ``gamma0`` to the next, similar solve (a warm-started MPC step).
        rejected: total rejected line-search trials (all problems).
        damping: ``B`` Levenberg-Marquardt dampings at the end (Gauss-Newton only): pass them as ``damping0`` to
            the next, similar solve.
    """

    x: Tensor
    cost: Tensor
    grad_norm: Tensor
    iterations: Tensor
    converged: Tensor
    evaluations: int = 0
    gamma: Tensor | None = None
    rejected: int = 0
    damping: Tensor | None = None


def _value_and_grad(fun: Objective, x: Tensor, rows: Tensor) -> tuple[Tensor, Tensor]:
    with torch.enable_grad():
        xr = x.detach().requires_grad_(True)
        f = fun(xr, rows)
        (g,) = torch.autograd.grad(f.sum(), xr)
    return f.detach(), g.detach()


def evaluate_rows(evaluate, x: Tensor, mask: Tensor, compact: bool, current: tuple[Tensor, ...]) -> tuple:
    """``(*outputs, rows evaluated)``: ``evaluate(x, rows)`` (a tuple of per-problem tensors) for the problems in
    ``mask`` (``B``). With ``compact`` only those rows are evaluated and written into ``current`` (in place: pass
    copies of what must stay), without it the whole batch is evaluated (fixed shapes, for a compiled objective)."""
    if not compact:
        return (*evaluate(x, torch.arange(x.shape[0])), x.shape[0])
    rows = mask.nonzero().squeeze(1)
    if rows.numel() == mask.numel():  # every problem: the outputs are the new values (no B x D x D copy-in)
        return (*evaluate(x, rows), int(rows.numel()))
    if rows.numel():
        for held, new in zip(current, evaluate(x[rows], rows), strict=True):
            held[rows] = new
    return (*current, int(rows.numel()))


def _evaluate(fun: Objective, x: Tensor, mask: Tensor, compact: bool, f: Tensor,
              g: Tensor) -> tuple[Tensor, Tensor, int]:
    """Cost, gradient and rows evaluated at ``x`` for the problems in ``mask`` (``B``); with ``compact`` the other
    rows keep ``f``, ``g`` (copies), without it the whole batch is evaluated."""
    return evaluate_rows(lambda xr, rows: _value_and_grad(fun, xr, rows), x, mask, compact, (f.clone(), g.clone()))


def _backtrack(step: Tensor, slope: Tensor, rise: Tensor, finite: Tensor) -> Tensor:
    """Next trial step (``B``) after rejecting ``step``: the minimiser of the quadratic with value 0 and slope
    ``slope`` at 0 and value ``rise`` (``f_try - f``) at ``step``, kept within ``[0.1, 0.5] * step``; a
    non-finite trial shrinks by 0.1."""
    curv = rise - slope * step  # > 0 whenever the Armijo test failed with slope < 0
    t = -slope * step * step / (2 * curv.clamp_min(1e-300))
    t = torch.minimum(torch.maximum(t, 0.1 * step), 0.5 * step)
    return torch.where(finite & torch.isfinite(t), t, 0.1 * step)


def batched_lbfgs(
    fun: Objective,
    x0: Tensor,
    max_iter: int = LBFGSSettings.max_iter,
    history: int = LBFGSSettings.history,
    gtol: float = LBFGSSettings.gtol,
    ftol: float = LBFGSSettings.ftol,
    max_linesearch: int = 20,
    c1: float = 1e-4,
    compact: bool = True,
    gamma0: Tensor | None = None,
) -> SolveResult:
    """Minimise ``B`` independent objectives with L-BFGS and a per-problem Armijo backtracking line search.

    The solver's settings default to :class:`~gpbal.control.solvers.LBFGS`'s (the one place they stand).

    Args:
        fun: ``fun(x, rows)`` maps ``B' x D`` points of the problems ``rows`` to their ``B'`` costs; row ``b`` of
            the cost may depend only on row ``b`` of the input.
        x0: ``B x D`` starting point (warm start).
        max_iter: iteration budget per problem.
        history: number of curvature pairs kept.
        gtol: a problem stops once its gradient norm is below this.
        ftol: ... or once an accepted step decreases its cost by less than ``ftol * (1 + |f|)``.
        max_linesearch: trial steps before a problem is declared stalled (it then keeps its point); each
            rejection shrinks the step by a factor in ``[0.1, 0.5]`` (safeguarded quadratic interpolation).
        c1: Armijo constant.
        compact: evaluate only the problems still in play; ``False`` always passes the whole batch (fixed shapes,
            for a compiled objective).
        gamma0: ``B`` positive initial inverse-Hessian scales (e.g. :attr:`SolveResult.gamma` of the previous
            solve); ``None``: the first step of each problem has unit length, ``-g / ||g||``.

    Returns:
        :class:`SolveResult`.
    """
    if x0.dim() != 2:
        raise ValueError(f"x0 must be B x D, got shape {tuple(x0.shape)}")
    B, D = x0.shape
    x = x0.detach().clone()
    f, g = _value_and_grad(fun, x, torch.arange(B))
    pairs = _History.empty(history, B, D, x)
    if gamma0 is None:
        gamma = 1.0 / g.norm(dim=1).clamp_min(1e-300)
    else:
        gamma = torch.as_tensor(gamma0, dtype=x.dtype).reshape(-1)
        if gamma.shape != (B,) or not bool(((gamma > 0) & torch.isfinite(gamma)).all()):
            raise ValueError(f"gamma0 must be {B} positive finite scales, got {gamma0}")
        gamma = gamma.clone()
    evaluations, rejected = B, 0
    active = g.norm(dim=1) > gtol
    converged = ~active
    iterations = torch.zeros(B, dtype=torch.long)
    for _ in range(max_iter):
        if not active.any():
            break
        d = pairs.direction(g, gamma)
        slope = (g * d).sum(1)
        not_descent = slope >= 0
        # a bad direction means the history is stale: restart from the unit-length gradient step
        gamma = torch.where(not_descent, 1.0 / g.norm(dim=1).clamp_min(1e-300), gamma)
        d = torch.where(not_descent[:, None], -gamma[:, None] * g, d)
        slope = torch.where(not_descent, -gamma * (g * g).sum(1), slope)
        pairs.valid &= ~not_descent[None, :]
        (x_new, f_new, g_new, accepted), n_rows, n_rejected = _armijo(fun, x, f, g, d, slope, active, compact,
                                                                      max_linesearch, c1)
        evaluations, rejected = evaluations + n_rows, rejected + n_rejected
        stalled = active & ~accepted
        moved = active & accepted
        gamma = pairs.store(x_new - x, g_new - g, moved, gamma)
        iterations = iterations + moved.long()
        small_decrease = moved & ((f - f_new) <= ftol * (1 + f.abs()))
        x, f, g = x_new, f_new, g_new
        done = moved & ((g.norm(dim=1) <= gtol) | small_decrease)
        converged = converged | done
        active = active & ~done & ~stalled
    return SolveResult(x=x, cost=f, grad_norm=g.norm(dim=1), iterations=iterations, converged=converged,
                       evaluations=evaluations, gamma=gamma, rejected=rejected)


@dataclass
class _History:
    """L-BFGS's curvature pairs ``(s, y)`` per problem (``size x B x D``), newest in slot ``(n_stored - 1) mod
    size``; ``valid`` marks the slots that count (``size x B``)."""

    S: Tensor
    Y: Tensor
    rho: Tensor
    valid: Tensor
    n_stored: int = 0

    @classmethod
    def empty(cls, size: int, B: int, D: int, like: Tensor) -> _History:
        return cls(like.new_zeros(size, B, D), like.new_zeros(size, B, D), like.new_zeros(size, B),
                   torch.zeros(size, B, dtype=torch.bool))

    def direction(self, g: Tensor, gamma: Tensor) -> Tensor:
        """``-H g`` (``B x D``) by the two-loop recursion from the scale ``gamma`` (``B``); slots ordered newest ->
        oldest, invalid slots contribute nothing."""
        S, Y, rho, valid, size = self.S, self.Y, self.rho, self.valid, self.S.shape[0]
        order = [(self.n_stored - 1 - j) % size for j in range(min(self.n_stored, size))]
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
        return -r

    def store(self, s: Tensor, y: Tensor, moved: Tensor, gamma: Tensor) -> Tensor:
        """Keep the pair ``(s, y)`` (``B x D``) of the problems that ``moved`` with positive curvature; returns the
        scales ``gamma`` updated where a pair was kept."""
        sy = (s * y).sum(1)
        store = moved & (sy > 1e-12 * (s.norm(dim=1) * y.norm(dim=1) + 1e-300))
        slot = self.n_stored % self.S.shape[0]
        self.S[slot] = torch.where(store[:, None], s, 0.0)
        self.Y[slot] = torch.where(store[:, None], y, 0.0)
        self.rho[slot] = torch.where(store, 1.0 / torch.where(store, sy, 1.0), 0.0)
        self.valid[slot] = store
        self.n_stored += 1
        return torch.where(store, sy / (y * y).sum(1).clamp_min(1e-300), gamma)


def _armijo(fun: Objective, x: Tensor, f: Tensor, g: Tensor, d: Tensor, slope: Tensor, active: Tensor,
            compact: bool, max_linesearch: int, c1: float) -> tuple[tuple[Tensor, ...], int, int]:
    """Backtracking from the unit step along ``d`` (``B x D``) for the ``active`` problems until the Armijo test
    passes: ``((x_new, f_new, g_new, accepted), rows evaluated, trials rejected)``; a problem that finds no step
    keeps its point (``accepted`` False)."""
    step = torch.where(active, torch.ones_like(f), torch.zeros_like(f))
    accepted = ~active
    x_new, f_new, g_new = x.clone(), f.clone(), g.clone()
    evaluations = rejected = 0
    for _ in range(max_linesearch):
        x_try = x + step[:, None] * d
        f_try, g_try, n_rows = _evaluate(fun, x_try, ~accepted, compact, f, g)
        evaluations += n_rows
        finite = torch.isfinite(f_try)
        ok = (~accepted) & finite & (f_try <= f + c1 * step * slope)
        x_new = torch.where(ok[:, None], x_try, x_new)
        f_new = torch.where(ok, f_try, f_new)
        g_new = torch.where(ok[:, None], g_try, g_new)
        rejected += int(((~accepted) & ~ok).sum())
        accepted = accepted | ok
        if accepted.all():
            break
        step = torch.where(accepted, step, _backtrack(step, slope, f_try - f, finite))
    return (x_new, f_new, g_new, accepted), evaluations, rejected
