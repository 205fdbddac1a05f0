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

import torch
from torch import Tensor

from gpbal.control.optim import Objective, SolveResult, _evaluate, _value_and_grad, evaluate_rows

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


def _direction(Hm: Tensor, diag: Tensor, lam: Tensor, g: Tensor) -> Tensor:
    """``-(H + lam diag(H))^-1 g`` per row (``B' x D``); rows whose factorisation fails take ``-g / diag``.

    Only the lower triangle of ``Hm`` is read (the Cholesky factorisation's), so ``Hm`` need not be symmetrised.
    """
    damped = Hm.clone()  # H + lam diag(H) without a B x D x D diag_embed (at B = 1024 each is 25 MB)
    damped.diagonal(dim1=-2, dim2=-1).add_(lam[:, None] * diag)
    chol, info = torch.linalg.cholesky_ex(damped)
    ok = info == 0
    if bool(ok.all()):
        return -torch.cholesky_solve(g.unsqueeze(-1), chol).squeeze(-1)
    d = -g / diag
    if bool(ok.any()):
        d[ok] = -torch.cholesky_solve(g[ok].unsqueeze(-1), chol[ok]).squeeze(-1)
    return d


def _raised(lam: Tensor) -> Tensor:
    """The damping after a rejected trial: ``10 lam``, from at least ``1e-3``."""
    return torch.where(lam < 1e-4, torch.full_like(lam, 1e-3), 10 * lam)


def _rows_of(t: Tensor, sel: Tensor, every: bool) -> Tensor:
    """``t[sel]``, or ``t`` itself when ``every`` row is selected (a boolean index copies, 25 MB for a B = 1024
    matrix batch)."""
    return t if every else t[sel]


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
    compact: bool = True,
    final_gradient: bool = True,
    trust_radius: float = math.inf,
    damping0: Tensor | None = None,
    linearise: Linearisation | None = None,
    trials: int = 1,
) -> SolveResult:
    """Minimise ``B`` independent objectives with Gauss-Newton steps, damped per problem (Levenberg-Marquardt)
    until they pass the Armijo test.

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
            warm-started MPC step): a problem whose quadratic model needed a large ``lam`` at the last control
            step starts there instead of paying the rejected trials again. Clipped to ``[damping,
            MAX_START_DAMPING]``: a problem that stalled (every trial rejected, ``lam`` ~1e8) would otherwise
            start the next solve with steps too short to recover. ``None``: every problem starts at
            ``damping``.
        linearise: optional ``linearise(x, rows) -> (f, g, H)`` that gives cost, gradient and curvature of the
            same objective in one pass (the MPC's linearised rollout): it replaces the autograd cost + gradient
            and the separate ``curvature`` call at every accepted point; ``fun`` still serves the trials (under
            ``no_grad``).
        trials: dampings tried together per line-search step (``lam``, then the rejection rule's next ones):
            ``fun`` gets each problem's rows ``trials`` times (trial-major), and a problem takes the first trial
            that passes, i.e. the step the one-at-a-time rule would take. An iteration's first step tries one
            damping while every problem in play is at the floor ``damping`` (its last step was accepted
            undamped, so the Gauss-Newton step alone is the likely one). Where a batch's cost is its number of
            operations (a handful of problems) the extra rows are nearly free and a rejected trial no longer costs
            a round; at large batches they are arithmetic, so 1. Needs ``compact``. ``max_linesearch`` still
            bounds the trials per iteration (in rounds of ``trials``).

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
    B, D = x0.shape
    x = x0.detach().clone()
    H_all = None  # B x D x D curvature at x, kept from the linearisation when there is one
    if linearise is None:
        f, g = _value_and_grad(fun, x, torch.arange(B))
    else:
        with torch.no_grad():
            f, g, H_all = linearise(x, torch.arange(B))
    evaluations, rejected = B, 0
    active = g.norm(dim=1) > gtol
    converged = ~active
    iterations = torch.zeros(B, dtype=torch.long)
    if damping0 is None:
        lam = torch.full((B,), damping, dtype=x.dtype)
    else:
        lam = torch.as_tensor(damping0, dtype=x.dtype).reshape(-1)
        if lam.shape != (B,) or not bool(torch.isfinite(lam).all()):
            raise ValueError(f"damping0 must be {B} finite dampings, got {damping0}")
        lam = lam.clamp(min=damping, max=max(damping, MAX_START_DAMPING))
    stale = torch.zeros(B, dtype=torch.bool)
    for it in range(max_iter):
        rows = active.nonzero().squeeze(1)
        if not rows.numel():
            break
        if H_all is not None:
            Hm = H_all if rows.numel() == B else H_all[rows]
        else:
            with torch.no_grad():
                Hm = curvature(x[rows], rows) if compact else curvature(x, torch.arange(B))[rows]
        # no symmetrisation: the factorisation reads the lower triangle only (and the diagonal is the same)
        diag = Hm.diagonal(dim1=-2, dim2=-1)
        diag = diag.clamp_min(1e-12 * diag.mean(-1, keepdim=True).clamp_min(1e-300))  # Marquardt scale, never 0
        g_rows = g[rows]
        pending = active.clone()
        x_new, f_new = x.clone(), f.clone()
        first = True
        tried = 0  # trials per problem so far in this iteration (max_linesearch bounds them)
        while tried < max_linesearch:
            sel = pending[rows]  # rows of Hm still looking for a step
            if not bool(sel.any()):
                break
            lam_rows = lam[rows][sel]
            every = bool(sel.all())
            H_sel, diag_sel, g_sel = (_rows_of(t, sel, every) for t in (Hm, diag, g_rows))
            # several dampings at once where one may be rejected: after a rejection, or when a problem's damping is
            # above the floor (its last step needed it); an undamped problem tries its Gauss-Newton step alone
            damped = (trials > 1 or first) and bool((lam_rows > damping).any())  # a problem above the floor
            k = trials if trials > 1 and (tried or damped) else 1
            k = min(k, max_linesearch - tried)
            tried += k
            lam_try = lam_rows.unsqueeze(0)  # k x B': the dampings tried together, in the rule's order
            if k > 1:
                ladder = [lam_rows]
                for _ in range(k - 1):
                    ladder.append(_raised(ladder[-1]))
                lam_try = torch.stack(ladder)
                d_sel = _direction(H_sel.repeat(k, 1, 1), diag_sel.repeat(k, 1), lam_try.reshape(-1),
                                   g_sel.repeat(k, 1)).view(k, -1, D)
            else:
                d_sel = _direction(H_sel, diag_sel, lam_rows, g_sel).unsqueeze(0)
            d_free = d_sel  # before the trust radius: the undamped one is the Newton decrement's step
            if math.isfinite(trust_radius):
                d_sel = d_sel * (trust_radius / d_sel.abs().amax(-1, keepdim=True).clamp_min(1e-300)).clamp_max(1.0)
            slope = (g_sel * d_sel).sum(-1)  # k x B'
            idx = rows[sel]
            if first:
                # Newton decrement: the model's predicted decrease; tiny means converged, no evaluation needed.
                # It is the undamped model's: a damped (short) step predicts a small decrease far from the optimum.
                slope0 = slope[0]
                if damped:
                    # the undamped step of the problems above the floor only; the others' is d_free[0] (the same
                    # factorisation, row by row): at B = 1024 a full extra one was ~50 ms per iteration
                    up = lam_rows > damping
                    H_up, diag_up, g_up = (_rows_of(t, up, bool(up.all())) for t in (H_sel, diag_sel, g_sel))
                    d0 = _direction(H_up, diag_up, torch.full_like(diag_up[:, 0], damping), g_up)
                    slope0 = (g_sel * d_free[0]).sum(1)
                    slope0[up] = (g_up * d0).sum(1)
                done_early = -0.5 * slope0 <= ftol * (1 + f[idx].abs())
                converged[idx[done_early]] = True
                active[idx[done_early]] = False
                pending[idx[done_early]] = False
                keep = ~done_early
                idx, d_sel, slope, lam_try = idx[keep], d_sel[:, keep], slope[:, keep], lam_try[:, keep]
                first = False
                if not idx.numel():
                    break
            x_try = (x[idx] + d_sel).reshape(-1, D)  # trial-major: row t * B' + b is problem idx[b]'s trial t
            if compact:
                f_try = _costs(fun, x_try, idx.repeat(k)).view(k, -1)
            else:
                x_full = x.clone()
                x_full[idx] = x_try
                f_try = _costs(fun, x_full, torch.arange(B))[idx].unsqueeze(0)
            evaluations += k * int(idx.numel()) if compact else B
            passed = torch.isfinite(f_try) & (f_try <= f[idx] + c1 * slope)
            ok = passed.any(0)
            if k > 1:  # the first passing trial is the one the one-at-a-time rule would have accepted
                pick = passed.long().argmax(0)
                cols = torch.arange(idx.numel())
                x_acc, f_acc, lam_acc = x_try.view(k, -1, D)[pick, cols], f_try[pick, cols], lam_try[pick, cols]
            else:
                pick, x_acc, f_acc, lam_acc = torch.zeros_like(idx), x_try, f_try[0], lam_try[0]
            x_new[idx[ok]], f_new[idx[ok]] = x_acc[ok], f_acc[ok]
            pending[idx[ok]] = False
            rejected += int(torch.where(ok, pick, k).sum())  # the trials before the accepted one
            # Levenberg-Marquardt: a rejected step raises the damping (the step shrinks and turns towards
            # -g / diag); an accepted one lowers it for the next iteration.
            lam[idx[ok]] = (lam_acc[ok] / 3).clamp_min(damping)
            lam[idx[~ok]] = _raised(lam_try[-1][~ok])
        moved = active & ~pending
        stalled = active & pending
        small_decrease = moved & ((f - f_new) <= ftol * (1 + f.abs()))
        if not final_gradient and it == max_iter - 1:
            # budget spent: the accepted point and its cost are known; skip the gradient nobody will use
            stale = moved
            f_moved, g_moved = f_new, g
        elif linearise is not None:
            f_moved, g_moved, H_all, n_rows = _relinearise(linearise, x_new, moved, compact, f, g, H_all)
            evaluations += n_rows
        else:
            f_moved, g_moved, n_rows = _evaluate(fun, x_new, moved, compact, f, g)
            evaluations += n_rows
        x = torch.where(moved[:, None], x_new, x)
        f, g = torch.where(moved, f_moved, f), torch.where(moved[:, None], g_moved, g)
        iterations = iterations + moved.long()
        done = moved & (((g.norm(dim=1) <= gtol) & ~stale) | small_decrease)
        converged = converged | done
        active = active & ~done & ~stalled
    grad_norm = torch.where(stale, torch.full_like(f, float("nan")), g.norm(dim=1))
    return SolveResult(x=x, cost=f, grad_norm=grad_norm, iterations=iterations, converged=converged,
                       evaluations=evaluations, rejected=rejected, damping=lam)
