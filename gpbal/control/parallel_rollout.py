"""The MPC's mean path across the whole horizon at once, and what one solve remembers of its paths.

A mean rollout (27a) is a recurrence, ``x(i+1) = x(i) F^T + mu(z(i)) G_acc^T + w(i) G_w^T`` with ``z(i) = (x(i),
dec(i))``, so it is ``H+1`` model calls one after another. At small batches each call costs its number of tensor
operations, not its arithmetic (a bikebot step is ~45 operations for an 800-point kernel row), and a Gauss-Newton
control step rolls out ~9 times. Written as one nonlinear system in all the states, the recurrence can be solved
by Newton's method instead: every iteration queries the model (mean and Jacobian) at all ``H+1`` steps in one
batch and solves the linearised recurrence in one triangular solve (:func:`linear_recurrence`), and from the
linearisation's own prediction of the trial path (``theta + S d``, error ``O(|d|^2)``) two iterations reach
~1e-12 (quadratic convergence). This is the DEER idea (Lim et al., "Parallelizing non-linear sequential models
over the sequence length", ICLR 2024) on the MPC's rollout. It pays the model ~3x the arithmetic of the
sequential rollout, so it serves small batches only (``MPCSettings.parallel_rollout_max_batch``); a path that
does not converge within the iteration budget is rolled out step by step.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor


def linear_recurrence(A: Tensor, r: Tensor, workspace: dict | None = None) -> Tensor:
    """``d(1..T)`` (``B x T x s``, or ``B x T x s x k``) of ``d(i+1) = A(i) d(i) + r(i)``, ``d(0) = 0``, by one
    triangular solve.

    Stacked, the recurrence is the block-bidiagonal system ``y(i) - A(i) y(i-1) = r(i)`` in ``y(i) = d(i+1)``:
    one unit lower-triangular ``Ts x Ts`` solve per problem (LAPACK's forward substitution), for one right-hand
    side (a path's Newton correction) or ``k`` (the MPC's state sensitivities to its ``k`` decisions). At the
    MPC's sizes (T = 28, s = 8, at most a few problems) that is a handful of operations where a Hillis-Steele
    prefix scan took ~55 (``log2 T`` levels of products and concatenations): 57 against 253 us at B = 1. It does
    ``T`` times the arithmetic of the step-by-step recurrence, so it serves small batches only.

    Args:
        A: ``B x T x s x s``; r: ``B x T x s`` or ``B x T x s x k``.
        workspace: a dict that keeps the ``B x Ts x Ts`` system matrix per shape between calls: only its block
            sub-diagonal is ever written (the solve reads the strict lower triangle), so the zeros are filled
            once. Filling a fresh one took ~0.3 ms at B = 3, T = 28, s = 6 (677 kB), ~6 % of a bikebot B = 1
            step that builds three; ``None``: a fresh matrix per call.
    """
    B, T, s = r.shape[:3]
    if A.shape != (B, T, s, s):
        raise ValueError(f"A must be {B} x {T} x {s} x {s} for r of shape {tuple(r.shape)}, got {tuple(A.shape)}")
    if workspace is None:
        M = r.new_zeros(B, T * s, T * s)
    else:
        key = (B, T, s, r.dtype, r.device)
        if key not in workspace:
            with torch.inference_mode(False):  # kept between calls: writable in either mode
                workspace[key] = r.new_zeros(B, T * s, T * s)
        M = workspace[key]
    # block (i, i-1) of the system is -A(i): the block sub-diagonal as a strided view of M
    M.view(B, T, s, T, s).diagonal(offset=-1, dim1=1, dim2=3).copy_(-A[:, 1:].permute(0, 2, 3, 1))
    y = torch.linalg.solve_triangular(M, r.reshape(B, T * s, -1), upper=False, unitriangular=True)
    return y.view(r.shape)


def newton_rollout(accel_jacobian: Callable[[Tensor], tuple[Tensor, Tensor]], guess: Tensor, dec: Tensor,
                   FT: Tensor, GT_acc: Tensor, drive: Tensor, tol: float, max_sweeps: int,
                   workspace: dict | None = None) -> Tensor | None:
    """The path of ``x(i+1) = x(i) F^T + acc(z(i)) G_acc^T + drive(i)``, ``z(i) = (x(i), dec(i))``, by Newton's
    method on all steps at once, or ``None`` if its defect is not below ``tol`` within ``max_sweeps`` model queries.

    Args:
        accel_jacobian: ``z`` (``B x T x (s + k)``) -> mean ``B x T x a`` and its Jacobian ``B x T x a x (s + k)``.
        guess: ``B x (T+1) x s`` starting path; ``guess[:, 0]`` is the initial state, kept.
        dec: ``B x T x k`` decisions; FT: ``s x s``; GT_acc: ``a x s``; drive: ``B x T x s``.
        tol: largest accepted defect ``|x(i+1) - step(x(i))|``, relative to ``1 + max |x|`` over the path: the
            defect's rounding floor scales with the states (the Furuta's paths stalled at 9e-11 after three
            sweeps, so an absolute 1e-10 sent 7 % of its rollouts to the step-by-step fallback).
        max_sweeps: model queries allowed (each gives the defect and, if needed, the next Newton correction).
        workspace: :func:`linear_recurrence`'s.

    Returns:
        ``B x (T+1) x s`` path, or ``None``.
    """
    s = guess.shape[-1]
    X = guess
    for _ in range(max_sweeps):
        acc, J = accel_jacobian(torch.cat([X[:, :-1], dec], dim=-1))
        defect = torch.baddbmm(drive, X[:, :-1], FT.expand(X.shape[0], -1, -1)) + acc @ GT_acc - X[:, 1:]
        if not bool(defect.abs().amax() > tol * (1.0 + X.abs().amax())):
            return X
        A = FT.T + GT_acc.T @ J[..., :s]  # B x T x s x s: d step(x(i)) / d x(i)
        X = torch.cat([X[:, :1], X[:, 1:] + linear_recurrence(A, defect, workspace)], dim=1)
    return None


class PathMemo:
    """What one batched solve knows of each problem's paths: the mean paths of the decisions it was last evaluated
    at, and the linearisation (point, path, sensitivities) of its current iterate.

    The Gauss-Newton solver linearises at the point a trial was just accepted at; the trial's cost came from the
    same mean rollout, so the linearisation reuses it (looked up only when the decisions are bit-for-bit those
    of the trial). A trial near a linearisation point starts its parallel rollout from the linear prediction
    ``theta + S (x - x_lin)``.

    Args:
        B: problems in the solve.
        keep_sensitivities: remember the linearisations' ``S`` (``B x (H+2) x 2m x D``; only needed, and only
            kept, when trials roll out in parallel).
        slots: paths kept per problem: the solver's ``trials`` (one evaluation then holds each problem up to
            that many times, and any one of them may be the accepted point).
    """

    def __init__(self, B: int, keep_sensitivities: bool, slots: int = 1) -> None:
        self.B, self.keep_sensitivities, self.slots = B, keep_sensitivities, slots
        self.x = self.theta = self.ad = self.kappa = self.has_kappa = None
        self.x_lin = self.theta_lin = self.S_lin = None

    def _slot(self, rows: Tensor) -> Tensor:
        """``B'``: each entry's occurrence among the earlier entries of ``rows`` (its slot; 0 when unique)."""
        if self.slots == 1:
            return torch.zeros_like(rows)
        return (rows[:, None] == rows[None, :]).tril(-1).sum(1)

    def store(self, x: Tensor, rows: Tensor, theta: Tensor, ad: Tensor, kappa: Tensor | None = None) -> None:
        """Record ``theta`` (``B' x (H+2) x 2m``) and ``ad`` (``B' x (H+2) x 2n``) as the path of ``x`` (``B' x D``)
        for problems ``rows`` (a problem listed ``k`` times fills its first ``k`` slots), and ``kappa`` (``B' x
        (H+1) x n``, gp_alpha's mean along the plan's inputs) when the evaluation computed it."""
        if self.x is None:
            self.x = x.new_full((self.slots, self.B, x.shape[1]), float("nan"))
            self.theta = theta.new_empty(self.slots, self.B, *theta.shape[1:])
            self.ad = ad.new_empty(self.slots, self.B, *ad.shape[1:])
            self.has_kappa = torch.zeros(self.slots, self.B, dtype=torch.bool)
        slot = self._slot(rows)
        self.x[slot, rows], self.theta[slot, rows], self.ad[slot, rows] = x, theta, ad
        self.has_kappa[slot, rows] = kappa is not None
        if kappa is not None:
            if self.kappa is None:
                self.kappa = kappa.new_empty(self.slots, self.B, *kappa.shape[1:])
            self.kappa[slot, rows] = kappa

    def lookup(self, x: Tensor, rows: Tensor) -> tuple[Tensor, Tensor, Tensor | None] | None:
        """The stored ``(theta, ad, kappa)`` of problems ``rows`` if every one was last evaluated at exactly ``x``
        (``kappa`` ``None`` unless every one of those evaluations computed it)."""
        if self.x is None:
            return None
        if self.slots == 1:
            if not bool((self.x[0, rows] == x).all()):
                return None
            slot = torch.zeros_like(rows)
        else:
            match = (self.x[:, rows] == x).all(-1)  # slots x B'
            if not bool(match.any(0).all()):
                return None
            slot = match.long().argmax(0)
        kappa = self.kappa[slot, rows] if self.kappa is not None and bool(self.has_kappa[slot, rows].all()) else None
        return self.theta[slot, rows], self.ad[slot, rows], kappa

    def linearised(self, x: Tensor, rows: Tensor, theta: Tensor, S: Tensor) -> None:
        """Record the linearisation of problems ``rows`` at ``x``: path ``theta``, ``S`` ``(H+2) x B' x 2m x D``."""
        if not self.keep_sensitivities:
            return
        if self.x_lin is None:
            self.x_lin = x.new_full((self.B, x.shape[1]), float("nan"))
            self.theta_lin = theta.new_empty(self.B, *theta.shape[1:])
            self.S_lin = S.new_empty(self.B, *S.shape[:1], *S.shape[2:])
        self.x_lin[rows], self.theta_lin[rows], self.S_lin[rows] = x, theta, S.transpose(0, 1)

    def guess(self, x: Tensor, rows: Tensor) -> Tensor | None:
        """``B' x (H+2) x 2m``: the linear prediction of the mean path at ``x`` (``B' x D``) for problems ``rows``,
        or ``None`` unless every one of them has a linearisation."""
        if self.x_lin is None:
            return None
        x_lin = self.x_lin[rows]
        if bool(torch.isnan(x_lin[:, 0]).any()):
            return None
        return self.theta_lin[rows] + (self.S_lin[rows] @ (x - x_lin)[:, None, :, None]).squeeze(-1)
