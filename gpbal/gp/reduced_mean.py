"""The posterior mean of an SE GP from a subset of its training inputs: ``mu(x) ~= k(x, Z) beta``.

The exact mean (7a) ``mu(x) = k(x, X) alpha`` costs one kernel entry per training input and query. For a smooth
kernel the rows ``k(x, X)`` live almost entirely in the span of a few columns: with ``Z`` the first ``r`` pivots of
a greedy pivoted Cholesky of ``K`` (the inputs that explain most of the kernel, Harbrecht et al. 2012), the Nystrom
identity ``k(x, X) ~= k(x, Z) K_ZZ^-1 K_ZX`` gives

    mu_r(x) = k(x, Z) beta,    beta = K_ZZ^-1 K_ZX alpha          (r x 1, computed once)

and its Jacobian in the same closed form as the exact mean's, with ``Z``, ``beta`` in place of ``X``, ``alpha``. At
``r = N`` it is the exact mean. ``r`` is the smallest power-of-two multiple of 8 whose largest error against the
exact mean, on the training inputs and on points uniform in their bounding box, is below a tolerance in the
output's standardised units. Measured on the bikebot's N = 800 GPs: ``r = 16`` for gp_theta (whose lengthscales
are 80-900x the data's spread, so its kernel is nearly rank-deficient and the exact mean itself carries ~2e-6
rounding) and ``r = 128`` for gp_alpha, at 1e-5; on the Furuta's, ``r = 128`` / ``256``.

The variance keeps the full training set (the MPC needs it at one step per control step, not along the horizon).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from gpbal.gp.se_query import se_kernel

__all__ = ["RESIDUAL_FLOOR", "ReducedMean", "greedy_pivots", "reduced_mean"]


@dataclass
class ReducedMean:
    """``centres`` ``p x r x d`` (lengthscale-scaled, a subset of the training inputs per output), their squared
    norms ``p x r``, ``weights`` ``p x r`` (``beta``), and the errors measured against the exact mean
    (standardised units: the mean's, and the largest entry of its Jacobian's, output per input standard deviation)."""

    centres: Tensor
    centres_sq: Tensor
    weights: Tensor
    max_error: float
    max_jacobian_error: float

    @property
    def rank(self) -> int:
        return int(self.weights.shape[-1])


def _mean_and_jacobian(s: Tensor, centres: Tensor, sq: Tensor, weights: Tensor, outputscale: Tensor
                       ) -> tuple[Tensor, Tensor]:
    """``p x Q`` mean and ``p x Q x d`` Jacobian (scaled units) of ``k(s, centres) weights``."""
    k = se_kernel(s, centres, sq, outputscale)
    mu = (k @ weights.unsqueeze(-1)).squeeze(-1)
    return mu, k @ (weights.unsqueeze(-1) * centres) - mu.unsqueeze(-1) * s


#: a pivot whose residual variance is below this fraction of the largest prior variance adds rounding, not rank:
#: the pivoting stops there (gp_theta on the bikebot reaches it after ~15 pivots: its kernel is nearly constant)
RESIDUAL_FLOOR = 1e-14


def greedy_pivots(K: Tensor, max_rank: int) -> tuple[Tensor, Tensor, Tensor]:
    """Greedy pivoted Cholesky of ``K`` (``p x N x N``) per output, to ``max_rank`` pivots or until the residual is
    exhausted (:data:`RESIDUAL_FLOOR`).

    Returns:
        ``(L, piv, rank)``: factor ``p x N x R`` (``K ~= L L^T``; the columns past an output's own rank are 0),
        pivots ``p x R`` and each output's rank ``p`` (its pivots past that are meaningless).
    """
    p, N, _ = K.shape
    rows = torch.arange(p)
    d = K.diagonal(dim1=-2, dim2=-1).clone()
    floor = RESIDUAL_FLOOR * d.amax(-1)
    L = K.new_zeros(p, N, max_rank)
    piv = torch.zeros(p, max_rank, dtype=torch.long)
    rank = torch.zeros(p, dtype=torch.long)
    for j in range(max_rank):
        val, i = d.max(-1)
        live = val > floor
        if not bool(live.any()):
            return L[..., :j], piv[:, :j], rank
        col = K[rows, :, i] - (L[..., :j] @ L[rows, i, :j].unsqueeze(-1)).squeeze(-1)  # p x N
        col = torch.where(live[:, None], col / val.clamp_min(floor).sqrt()[:, None], 0.0)
        L[..., j], piv[:, j] = col, i
        d = d - col.pow(2)
        d[rows, i] = torch.where(live, 0.0, d[rows, i])
        d = torch.where(live[:, None], d, -torch.inf)  # an exhausted output stays exhausted
        rank += live.long()
    return L, piv, rank


def _truncated(train: Tensor, alpha: Tensor, L: Tensor, piv: Tensor, rank: Tensor,
               r: int) -> tuple[Tensor, Tensor]:
    """Centres ``p x r x d`` and weights ``p x r`` of the first ``r`` pivots (an output with fewer pivots repeats its
    first centre with weight 0).

    The pivoted factor reproduces the pivot rows exactly (``K_ZX = L_Z L^T``, ``K_ZZ = L_Z L_Z^T`` with ``L_Z`` its
    ``r x r`` lower-triangular pivot rows), so ``beta = K_ZZ^-1 K_ZX alpha = L_Z^-T (L^T alpha)``: one triangular
    solve with the factor, not a new factorisation of the ill-conditioned ``K_ZZ``.
    """
    p, _, dim = train.shape
    centres = train.new_empty(p, r, dim)
    weights = alpha.new_zeros(p, r)
    for j in range(p):
        q = min(r, int(rank[j]))
        idx = piv[j, :q]
        Lq = L[j, :, :q]
        beta = torch.linalg.solve_triangular(Lq[idx].mT, (Lq.mT @ alpha[j]).unsqueeze(-1), upper=True).squeeze(-1)
        centres[j, :q], centres[j, q:] = train[j, idx], train[j, idx[:1]]
        weights[j, :q] = beta
    return centres, weights


def reduced_mean(K: Tensor, train: Tensor, alpha: Tensor, outputscale: Tensor, lengthscale: Tensor, check: Tensor,
                 max_error: float) -> ReducedMean | None:
    """The smallest reduced mean within ``max_error`` of the exact one on ``check``, or ``None`` if only ``r = N``
    is (then nothing is gained).

    Args:
        K: ``p x N x N`` training kernel (no noise); train: ``p x N x d`` scaled training inputs; alpha: ``p x N``;
            outputscale: ``p``; lengthscale: ``p x d`` (standardised units: the Jacobian's error is reported per
            standardised input).
        check: ``p x Q x d`` scaled points the error is measured on.
        max_error: largest ``|mu_r - mu|`` allowed on ``check`` (standardised output units).
    """
    if not max_error > 0:
        raise ValueError(f"max_error must be > 0, got {max_error}")
    N = train.shape[1]
    exact, exact_jac = _mean_and_jacobian(check, train, train.pow(2).sum(-1), alpha, outputscale)
    L, piv, rank = greedy_pivots(K, N // 2)
    r = 8
    while r <= N // 2:
        centres, weights = _truncated(train, alpha, L, piv, rank, r)
        sq = centres.pow(2).sum(-1)
        mu, jac = _mean_and_jacobian(check, centres, sq, weights, outputscale)
        err = float((mu - exact).abs().max())
        if err <= max_error:
            jac_err = float(((jac - exact_jac) / lengthscale.unsqueeze(1)).abs().max())
            return ReducedMean(centres, sq, weights, err, jac_err)
        if r >= int(rank.max()):  # every output's residual exhausted: more centres add nothing
            return None
        r *= 2
    return None
