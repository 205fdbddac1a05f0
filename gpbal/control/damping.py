"""The Levenberg-Marquardt steps of the batched Gauss-Newton solver (:mod:`gpbal.control.newton`): the damped
direction ``-(H + lam diag(H))^-1 g`` per problem, the damping ladder a rejected step climbs, and several dampings
solved together, within a trust radius."""

from __future__ import annotations

import math

import torch
from torch import Tensor


def direction(Hm: Tensor, diag: Tensor, lam: Tensor, g: Tensor) -> Tensor:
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


def raised(lam: Tensor) -> Tensor:
    """The damping after a rejected trial: ``10 lam``, from at least ``1e-3``."""
    return torch.where(lam < 1e-4, torch.full_like(lam, 1e-3), 10 * lam)


def rows_of(t: Tensor, sel: Tensor, every: bool) -> Tensor:
    """``t[sel]``, or ``t`` itself when ``every`` row is selected (a boolean index copies, 25 MB for a B = 1024
    matrix batch)."""
    return t if every else t[sel]


def damped_steps(H_sel: Tensor, diag_sel: Tensor, g_sel: Tensor, lam_rows: Tensor, k: int,
                 trust_radius: float) -> tuple[Tensor, Tensor, Tensor]:
    """The ``k`` dampings tried together (``k x B'``, ``lam`` then the rejection rule's next ones), their steps
    within the trust radius (``k x B' x D``) and the same steps before it (the Newton decrement's)."""
    lam_try = lam_rows.unsqueeze(0)  # k x B': the dampings tried together, in the rule's order
    if k > 1:
        ladder = [lam_rows]
        for _ in range(k - 1):
            ladder.append(raised(ladder[-1]))
        lam_try = torch.stack(ladder)
        d_sel = direction(H_sel.repeat(k, 1, 1), diag_sel.repeat(k, 1), lam_try.reshape(-1),
                           g_sel.repeat(k, 1)).view(k, -1, g_sel.shape[-1])
    else:
        d_sel = direction(H_sel, diag_sel, lam_rows, g_sel).unsqueeze(0)
    d_free = d_sel  # before the trust radius: the undamped one is the Newton decrement's step
    if math.isfinite(trust_radius):
        d_sel = d_sel * (trust_radius / d_sel.abs().amax(-1, keepdim=True).clamp_min(1e-300)).clamp_max(1.0)
    return lam_try, d_sel, d_free
