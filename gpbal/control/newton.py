"""Batched Gauss-Newton for many independent least-squares-like problems in one tensor.

Every term of the MPC cost (33) along the mean path is a weighted sum of squares of quantities the rollout
computes (tracking errors, balance profile, inputs, the terminal error), so its Hessian is well approximated
by ``2 J^T W J`` from the rollout's linearisation: the Gauss-Newton matrix. One Gauss-Newton step then does
what many first-order or quasi-Newton steps do, and it is invariant to the scaling of the decision
variables (metres vs radians, ``q1 = 1000`` vs ``r = 1``), which is what made L-BFGS start badly on every
control step (its history is empty at each new step, so its first direction is the raw gradient).

Per iteration and per problem: one cost + gradient (autograd; the gradient is exact, including the terms
the Gauss-Newton matrix leaves out, the covariance terms ``tr(Q Sigma)`` and ``nu ||Sigma_alpha||``), one
linearisation pass for the matrix, a ``D x D`` Cholesky solve, and Levenberg-Marquardt trials on the cost
alone (no gradient): the damping rises on a rejected step and falls on an accepted one. A problem stops when
the predicted decrease ``-g^T d / 2`` (the Newton decrement) or the gradient norm is small, before paying for
a trial.

With a ``linearise`` callable (the MPC's ``controller.mpc.gradient=linearised``) the cost + gradient and the matrix
come from one pass at every accepted point, without autograd: an iteration is one linearisation and its trials.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from gpbal.control.damping import damped_steps, direction, raised, rows_of
from gpbal.control.optim import Objective, SolveResult, _evaluate, _value_and_grad, evaluate_rows
from gpbal.control.solver_settings import GaussNewtonSettings

#: ``curvature(x, rows)``: ``B' x D x D`` positive semi-definite Hessian approximations at the ``B' x D`` points
Curvature = Callable[[Tensor, Tensor], Tensor]
#: ``linearise(x, rows)``: costs ``B'``, gradients ``B' x D`` and curvatures ``B' x D x D`` at once
Linearisation = Callable[[Tensor, Tensor], tuple[Tensor, Tensor, Tensor]]

#: largest carried-over starting damping (``damping0``): ``H + diag(H)``, a step about half the Gauss-Newton one
#: along the dominant directions, is what the bikebot circle's input bound needed after a cold start (1e-3 ->
#: 1 in four rejected trials, docs/solver_profile.md)
MAX_START_DAMPING = 1.0


def _costs(fun: Objective, x: Tensor, rows: Tensor) -> Tensor:
    """Costs of the points ``x`` (``B' x D``) of problems ``rows``, without a graph."""
    with torch.no_grad():
        return fun(x, rows)


def _relinearise(linearise: Linearisation, x: Tensor, mask: Tensor, compact: bool, f: Tensor, g: Tensor,
                 H: Tensor) -> tuple[Tensor, Tensor, Tensor, int]:
    """:func:`~gpbal.control.optim._evaluate` for a linearisation: cost, gradient and curvature at ``x`` for the
    problems in ``mask`` (copies of the others' kept), and the rows evaluated."""
    with torch.no_grad():  # H is the solver's own: updated in place
        return evaluate_rows(linearise, x, mask, compact, (f.clone(), g.clone(), H))


@dataclass
class _Run:
    """What stays fixed during one batched Gauss-Newton solve (the settings and the problem's callables)."""

    fun: Objective
    curvature: Curvature
    linearise: Linearisation | None
    compact: bool
    final_gradient: bool
    trust_radius: float
    trials: int
    damping: float
    ftol: float
    gtol: float
    c1: float
    max_linesearch: int


@dataclass
class _Iterate:
    """Per-problem state of a batched Gauss-Newton solve (``B`` rows each; ``H_all`` the kept curvature)."""

    x: Tensor
    f: Tensor
    g: Tensor
    H_all: Tensor | None
    lam: Tensor
    active: Tensor
    converged: Tensor
    iterations: Tensor
    stale: Tensor
    evaluations: int = 0
    rejected: int = 0


def batched_gauss_newton(
    fun: Objective,
    curvature: Curvature,
    x0: Tensor,
    max_iter: int = GaussNewtonSettings.max_iter,
    gtol: float = GaussNewtonSettings.gtol,
    ftol: float = GaussNewtonSettings.ftol,
    max_linesearch: int = 12,
    c1: float = 1e-4,
    damping: float = 1e-9,
    compact: bool = True,
    final_gradient: bool = GaussNewtonSettings.final_gradient,
    trust_radius: float = math.inf,
    damping0: Tensor | None = None,
    linearise: Linearisation | None = None,
    trials: int = 1,
) -> SolveResult:
    """Minimise ``B`` independent objectives with Gauss-Newton steps, damped per problem (Levenberg-Marquardt)
    until they pass the Armijo test. The settings :class:`~gpbal.control.solvers.GaussNewton` has default to its.

    Args:
        fun: ``fun(x, rows)`` maps ``B' x D`` points of the problems ``rows`` to their ``B'`` costs (row ``b`` of
            the cost depends only on row ``b`` of the input).
        curvature: ``curvature(x, rows)`` -> ``B' x D x D`` PSD approximation of the Hessian of ``fun``.
        x0: ``B x D`` starting point (warm start).
        max_iter: iteration budget per problem.
        gtol: a problem stops once its gradient norm is below this.
        ftol: ... or once its predicted (Newton-decrement) or accepted decrease is below ``ftol * (1 + |f|)``.
        max_linesearch: trial steps (each with a larger damping) before a problem is declared stalled (it keeps
            its point).
        c1: Armijo constant.
        damping: smallest Levenberg-Marquardt damping ``lam`` (the matrix used is ``H + lam diag(H)``); a
            rejected step multiplies a problem's ``lam`` by 10 (from at least 1e-3), an accepted one divides it
            by 3, so a problem whose quadratic model is poor (a soft bound about to become active, strong
            nonlinearity) takes shorter steps turned towards the scaled gradient.
        compact: evaluate only the problems still in play; ``False`` always passes the whole batch (fixed shapes,
            for a compiled objective and curvature).
        final_gradient: evaluate the gradient at the point the last budgeted iteration accepted. ``False`` saves
            that cost + gradient pass (a third of a one-iteration warm-started MPC step) for a real-time loop:
            the point and its cost are the same, but those problems report ``grad_norm`` NaN.
        trust_radius: largest change of any one decision in one iteration (infinity norm, in the decisions'
            own units); a longer step is shortened along its direction. It keeps a few warm-started
            iterations near the warm start, i.e. near where the model was right at the previous control
            step, where a converged step may move into the model's extrapolation. ``inf``: off.
        damping0: ``B`` starting dampings, e.g. :attr:`SolveResult.damping` of the previous, similar solve (a
            warm-started MPC step: a problem starts where its last step's damping ended instead of paying the
            rejected trials again), clipped to ``[damping, MAX_START_DAMPING]`` (a stalled problem's ``lam`` ~1e8
            would start the next solve with steps too short to recover). ``None``: ``damping`` everywhere.
        linearise: optional ``linearise(x, rows) -> (f, g, H)`` that gives cost, gradient and curvature of the
            same objective in one pass (the MPC's linearised rollout): it replaces the autograd cost + gradient
            and the separate ``curvature`` call at every accepted point; ``fun`` still serves the trials (under
            ``no_grad``).
        trials: dampings tried together per line-search step (``lam``, then the rejection rule's next ones;
            ``fun`` gets each problem's rows ``trials`` times, trial-major): a problem takes the first that passes,
            the step the one-at-a-time rule would take; an iteration whose problems all sit at the floor
            ``damping`` tries one. Worth it where a batch's cost is its number of operations (a few problems);
            needs ``compact``; ``max_linesearch`` bounds the trials per iteration (in rounds of ``trials``).

    Returns:
        :class:`~gpbal.control.optim.SolveResult`; ``evaluations`` counts the rows of cost + gradient calls
        and of cost-only line-search calls; ``damping`` is each problem's damping for a next solve.
    """
    if x0.dim() != 2:
        raise ValueError(f"x0 must be B x D, got shape {tuple(x0.shape)}")
    if not trust_radius > 0:
        raise ValueError(f"trust_radius must be > 0 (inf: off), got {trust_radius}")
    if not isinstance(trials, int) or trials < 1 or (trials > 1 and not compact):
        raise ValueError(f"trials must be an integer >= 1 (> 1 only with compact=True), got {trials}")
    run = _Run(fun, curvature, linearise, compact, final_gradient, trust_radius, trials, damping, ftol, gtol, c1,
               max_linesearch)
    st = _start(run, x0, damping0)
    for it in range(max_iter):
        rows = st.active.nonzero().squeeze(1)
        if not rows.numel():
            break
        pending, x_new, f_new = _line_search(run, st, rows)
        _accept(run, st, pending, x_new, f_new, last=it == max_iter - 1)
    grad_norm = torch.where(st.stale, torch.full_like(st.f, float("nan")), st.g.norm(dim=1))
    return SolveResult(x=st.x, cost=st.f, grad_norm=grad_norm, iterations=st.iterations, converged=st.converged,
                       evaluations=st.evaluations, rejected=st.rejected, damping=st.lam)


def _start(run: _Run, x0: Tensor, damping0: Tensor | None) -> _Iterate:
    """The iterate at the warm start ``x0``: cost, gradient (and curvature with a linearisation), dampings."""
    B = x0.shape[0]
    x = x0.detach().clone()
    H_all = None  # B x D x D curvature at x, kept from the linearisation when there is one
    if run.linearise is None:
        f, g = _value_and_grad(run.fun, x, torch.arange(B))
    else:
        with torch.no_grad():
            f, g, H_all = run.linearise(x, torch.arange(B))
    active = g.norm(dim=1) > run.gtol
    if damping0 is None:
        lam = torch.full((B,), run.damping, dtype=x.dtype)
    else:
        lam = torch.as_tensor(damping0, dtype=x.dtype).reshape(-1)
        if lam.shape != (B,) or not bool(torch.isfinite(lam).all()):
            raise ValueError(f"damping0 must be {B} finite dampings, got {damping0}")
        lam = lam.clamp(min=run.damping, max=max(run.damping, MAX_START_DAMPING))
    return _Iterate(x=x, f=f, g=g, H_all=H_all, lam=lam, active=active, converged=~active,
                    iterations=torch.zeros(B, dtype=torch.long), stale=torch.zeros(B, dtype=torch.bool),
                    evaluations=B)


def _line_search(run: _Run, st: _Iterate, rows: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """One iteration's damped trials for the problems ``rows`` in play: ``(pending B, x_new B x D, f_new B)``,
    ``pending`` marking the problems that found no acceptable step (``st.lam``, counters and convergence of the
    problems stopped by their Newton decrement updated in place)."""
    if st.H_all is not None:
        Hm = st.H_all if rows.numel() == st.x.shape[0] else st.H_all[rows]
    else:
        with torch.no_grad():
            Hm = (run.curvature(st.x[rows], rows) if run.compact
                  else run.curvature(st.x, torch.arange(st.x.shape[0]))[rows])
    # no symmetrisation: the factorisation reads the lower triangle only (and the diagonal is the same)
    diag = Hm.diagonal(dim1=-2, dim2=-1)
    diag = diag.clamp_min(1e-12 * diag.mean(-1, keepdim=True).clamp_min(1e-300))  # Marquardt scale, never 0
    g_rows = st.g[rows]
    pending = st.active.clone()
    x_new, f_new = st.x.clone(), st.f.clone()
    first = True
    tried = 0  # trials per problem so far in this iteration (max_linesearch bounds them)
    while tried < run.max_linesearch:
        sel = pending[rows]  # rows of Hm still looking for a step
        if not bool(sel.any()):
            break
        lam_rows = st.lam[rows][sel]
        every = bool(sel.all())
        H_sel, diag_sel, g_sel = (rows_of(t, sel, every) for t in (Hm, diag, g_rows))
        # several dampings at once where one may be rejected: after a rejection, or when a problem's damping is
        # above the floor (its last step needed it); an undamped problem tries its Gauss-Newton step alone
        damped = (run.trials > 1 or first) and bool((lam_rows > run.damping).any())  # a problem above the floor
        k = run.trials if run.trials > 1 and (tried or damped) else 1
        k = min(k, run.max_linesearch - tried)
        tried += k
        lam_try, d_sel, d_free = damped_steps(H_sel, diag_sel, g_sel, lam_rows, k, run.trust_radius)
        slope = (g_sel * d_sel).sum(-1)  # k x B'
        idx = rows[sel]
        if first:
            keep = _decrement_stops(run, st, pending, idx, (H_sel, diag_sel, g_sel), lam_rows, d_free, slope, damped)
            idx, d_sel, slope, lam_try = idx[keep], d_sel[:, keep], slope[:, keep], lam_try[:, keep]
            first = False
            if not idx.numel():
                break
        _try_steps(run, st, pending, x_new, f_new, idx, d_sel, slope, lam_try)
    return pending, x_new, f_new


def _decrement_stops(run: _Run, st: _Iterate, pending: Tensor, idx: Tensor, sel: tuple[Tensor, Tensor, Tensor],
                     lam_rows: Tensor, d_free: Tensor, slope: Tensor, damped: bool) -> Tensor:
    """``B'``: the problems ``idx`` whose Newton decrement (the undamped model's predicted decrease) is not below
    ``ftol``; the others are marked converged and stop here, before paying for a trial. A damped (short) step
    predicts a small decrease far from the optimum, so the decrement is always the undamped step's."""
    H_sel, diag_sel, g_sel = sel
    slope0 = slope[0]
    if damped:
        # the undamped step of the problems above the floor only; the others' is d_free[0] (the same
        # factorisation, row by row): at B = 1024 a full extra one was ~50 ms per iteration
        up = lam_rows > run.damping
        H_up, diag_up, g_up = (rows_of(t, up, bool(up.all())) for t in (H_sel, diag_sel, g_sel))
        d0 = direction(H_up, diag_up, torch.full_like(diag_up[:, 0], run.damping), g_up)
        slope0 = (g_sel * d_free[0]).sum(1)
        slope0[up] = (g_up * d0).sum(1)
    done_early = -0.5 * slope0 <= run.ftol * (1 + st.f[idx].abs())
    st.converged[idx[done_early]] = True
    st.active[idx[done_early]] = False
    pending[idx[done_early]] = False
    return ~done_early


def _try_steps(run: _Run, st: _Iterate, pending: Tensor, x_new: Tensor, f_new: Tensor, idx: Tensor, d_sel: Tensor,
               slope: Tensor, lam_try: Tensor) -> None:
    """Evaluate the trial points ``x[idx] + d_sel`` (``k x B' x D``, trial-major) and accept per problem the first
    that passes the Armijo test (into ``x_new``, ``f_new``; ``pending`` cleared); the dampings move by the
    Levenberg-Marquardt rule: a rejected step raises it (the step shrinks and turns towards ``-g / diag``), an
    accepted one lowers it for the next iteration."""
    k, D = d_sel.shape[0], st.x.shape[1]
    B = st.x.shape[0]
    x_try = (st.x[idx] + d_sel).reshape(-1, D)  # trial-major: row t * B' + b is problem idx[b]'s trial t
    if run.compact:
        f_try = _costs(run.fun, x_try, idx.repeat(k)).view(k, -1)
    else:
        x_full = st.x.clone()
        x_full[idx] = x_try
        f_try = _costs(run.fun, x_full, torch.arange(B))[idx].unsqueeze(0)
    st.evaluations += k * int(idx.numel()) if run.compact else B
    passed = torch.isfinite(f_try) & (f_try <= st.f[idx] + run.c1 * slope)
    ok = passed.any(0)
    if k > 1:  # the first passing trial is the one the one-at-a-time rule would have accepted
        pick = passed.long().argmax(0)
        cols = torch.arange(idx.numel())
        x_acc, f_acc, lam_acc = x_try.view(k, -1, D)[pick, cols], f_try[pick, cols], lam_try[pick, cols]
    else:
        pick, x_acc, f_acc, lam_acc = torch.zeros_like(idx), x_try, f_try[0], lam_try[0]
    x_new[idx[ok]], f_new[idx[ok]] = x_acc[ok], f_acc[ok]
    pending[idx[ok]] = False
    st.rejected += int(torch.where(ok, pick, k).sum())  # the trials before the accepted one
    st.lam[idx[ok]] = (lam_acc[ok] / 3).clamp_min(run.damping)
    st.lam[idx[~ok]] = raised(lam_try[-1][~ok])


def _accept(run: _Run, st: _Iterate, pending: Tensor, x_new: Tensor, f_new: Tensor, last: bool) -> None:
    """Move the problems that found a step to it, with cost and gradient (and curvature) there; stop those that
    converged or stalled (``st`` updated in place). ``last``: the iteration budget is spent."""
    moved = st.active & ~pending
    stalled = st.active & pending
    f, g = st.f, st.g
    small_decrease = moved & ((f - f_new) <= run.ftol * (1 + f.abs()))
    if not run.final_gradient and last:
        # budget spent: the accepted point and its cost are known; skip the gradient nobody will use
        st.stale = moved
        f_moved, g_moved = f_new, g
    elif run.linearise is not None:
        f_moved, g_moved, st.H_all, n_rows = _relinearise(run.linearise, x_new, moved, run.compact, f, g, st.H_all)
        st.evaluations += n_rows
    else:
        f_moved, g_moved, n_rows = _evaluate(run.fun, x_new, moved, run.compact, f, g)
        st.evaluations += n_rows
    st.x = torch.where(moved[:, None], x_new, st.x)
    st.f, st.g = torch.where(moved, f_moved, f), torch.where(moved[:, None], g_moved, g)
    st.iterations = st.iterations + moved.long()
    done = moved & (((st.g.norm(dim=1) <= run.gtol) & ~st.stale) | small_decrease)
    st.converged = st.converged | done
    st.active = st.active & ~done & ~stalled
