"""Fused SE-kernel posterior query with a hand-derived backward pass.

The MPC queries the GP mean, its gradient and the variance at every horizon step and backpropagates through
all three. Left to autograd, one query is ~15 elementwise and matmul nodes on ``p x Q x N`` tensors forward and
as many backward (the clamp, exp, products and their gradients); most of them only move memory. Here the
forward is three batched matmuls plus one exp, and the backward folds every incoming gradient into one
``p x Q x N`` coefficient ``c`` and two more matmuls:

with ``s`` the lengthscale-scaled query, ``X_i`` the scaled training inputs, ``k_i = s_f exp(-|s - X_i|^2 / 2)``,

    mu = sum_i alpha_i k_i,    dmu/ds = sum_i alpha_i k_i (X_i - s),    var = s_f - |W^T k|^2  (or |L^-1 k|^2)

and since ``dk_i/ds = k_i (X_i - s)``, for incoming gradients ``g_mu``, ``g_J``, ``g_var``

    c_i    = alpha_i (g_mu + g_J . X_i - g_J . s) - 2 g_var (W W^T k)_i     (exact: (L^-T L^-1 k)_i)
    dL/ds  = sum_i c_i k_i (X_i - s) - mu g_J.

Everything is in standardised units; the raw-unit affine maps around it stay with autograd (``p x Q`` sized).
Measured against autograd through the same formulas in tests/test_gp_predictor.py (``gradcheck``).
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

__all__ = ["se_kernel", "se_query", "se_query_constants", "se_query_nograd", "se_reduced"]


def se_kernel(s: Tensor, train: Tensor, train_sq: Tensor, outputscale: Tensor) -> Tensor:
    """``p x Q x N`` kernel block of scaled queries ``s`` (``p x Q x d``) against ``train`` (``p x N x d``).

    The log-kernel comes from one matmul (:func:`_log_kernel_factors`), then an in-place exp. No clamp of the
    squared distance at 0: a rounding-negative distance only occurs at a training point, where ``exp`` of
    ``+1e-16`` is still 1 to machine precision.
    """
    s_aug, x_aug = _log_kernel_factors(s, train, train_sq, outputscale)
    return torch.bmm(s_aug, x_aug.mT).exp_()


def se_reduced(k: Tensor, basis: Tensor | None, chol: Tensor) -> tuple[Tensor, Tensor]:
    """``(k^T (K + s^2 I)^-1 k, factor)`` per query (``p x Q``), with the factor the backward needs.

    Low rank: ``u = k W`` (``p x Q x r``); exact: ``v = L^-1 k^T`` (``p x N x Q``).
    """
    if basis is not None:
        u = k @ basis
        return u.pow(2).sum(-1), u
    v = torch.linalg.solve_triangular(chol, k.mT, upper=False)
    return v.pow(2).sum(-2), v


def _log_kernel_factors(s: Tensor, train: Tensor, train_sq: Tensor, outputscale: Tensor) -> tuple[Tensor, Tensor]:
    """``(s_aug, x_aug)`` with ``s_aug @ x_aug^T = log k = s.X - |s|^2 / 2 - |X|^2 / 2 + log s_f`` (``p x Q x (d+2)``,
    ``p x N x (d+2)``): the whole log-kernel block in one matmul instead of a broadcast sum, a matmul and a scale."""
    return _query_factor(s), _train_factor(train, train_sq, outputscale)


def _query_factor(s: Tensor) -> Tensor:
    """``p x Q x (d+2)``: ``[s, -|s|^2 / 2, 1]``, the query side of :func:`_log_kernel_factors`."""
    return torch.cat([s, -0.5 * s.pow(2).sum(-1, keepdim=True), torch.ones_like(s[..., :1])], -1)


def _train_factor(train: Tensor, train_sq: Tensor, outputscale: Tensor) -> Tensor:
    """``p x N x (d+2)``: ``[X, 1, log s_f - |X|^2 / 2]``, the training side of :func:`_log_kernel_factors`."""
    ones_n = train.new_ones(*train.shape[:-1], 1)
    return torch.cat([train, ones_n, (torch.log(outputscale).unsqueeze(-1) - 0.5 * train_sq).unsqueeze(-1)], -1)


class _SEQuery(torch.autograd.Function):
    """Each ``p x Q x N`` block is written once and read as few times as possible: a query at N = 800 is
    memory-bound (its matmuls have inner dimension d, r <= 64), so the passes over the block are the cost.

    Forward: one matmul writes ``log k``, an in-place exp, one matmul ``k @ [alpha, alpha X, W]`` reads it for the
    mean, the Jacobian and the low-rank variance together. Backward: one matmul writes the coefficient block
    ``c = [c0, g_J, -2 g_var u] @ [alpha, alpha X, W]^T`` (all of ``c_i`` above), an in-place product with ``k``,
    one matmul ``(c k) @ [X, 1]`` for the gradient. Measured at B = 1024 in ``benchmarks/control_latency.py``.
    """

    @staticmethod
    def forward(ctx, s, train, train_sq, alpha, outputscale, chol, basis, want_jac: bool, want_var: bool):
        d = s.shape[-1]
        k = se_kernel(s, train, train_sq, outputscale)
        cols = [alpha.unsqueeze(-1)]
        if want_jac:
            cols.append(alpha.unsqueeze(-1) * train)
        lowrank = want_var and basis is not None
        if lowrank:
            cols.append(basis)
        out = torch.bmm(k, torch.cat(cols, -1))  # p x Q x (1 [+ d] [+ r])
        mu = out[..., 0]
        jac = out[..., 1 : 1 + d] - mu.unsqueeze(-1) * s if want_jac else None
        factor, var = None, None
        if lowrank:
            factor = out[..., 1 + (d if want_jac else 0) :]  # u = k W
            var = outputscale.unsqueeze(-1) - factor.pow(2).sum(-1)
        elif want_var:
            reduced, factor = se_reduced(k, None, chol)
            var = outputscale.unsqueeze(-1) - reduced
        ctx.save_for_backward(s, train, alpha, k, mu, chol, basis if lowrank else None, factor)
        # an output not computed or not used (e.g. the variance) arrives as None and costs nothing backward
        ctx.set_materialize_grads(False)
        return mu, jac, var

    @staticmethod
    @once_differentiable
    def backward(ctx, g_mu, g_jac, g_var):
        s, train, alpha, k, mu, chol, basis, factor = ctx.saved_tensors
        if g_mu is None and g_jac is None and g_var is None:
            return (None,) * 9
        # c_i = alpha_i c0 + g_J . (alpha_i X_i) [- 2 g_var (W u)_i], c0 = g_mu - g_J . s
        c0 = torch.zeros_like(mu) if g_mu is None else g_mu
        g_cols, x_cols = [], []
        if g_jac is not None:
            c0 = c0 - (g_jac * s).sum(-1)
            g_cols.append(g_jac)
            x_cols.append(alpha.unsqueeze(-1) * train)
        g_cols.append(c0.unsqueeze(-1))
        x_cols.append(alpha.unsqueeze(-1))
        if g_var is not None and basis is not None:
            g_cols.append(-2.0 * g_var.unsqueeze(-1) * factor)
            x_cols.append(basis)
        coef = torch.bmm(torch.cat(g_cols, -1), torch.cat(x_cols, -1).mT)  # p x Q x N
        if g_var is not None and basis is None:  # exact variance: L^-T L^-1 k^T, as Q x N
            coef = coef - 2.0 * g_var.unsqueeze(-1) * torch.linalg.solve_triangular(chol.mT, factor, upper=True).mT
        ck = coef.mul_(k)
        t = torch.bmm(ck, torch.cat([train, train.new_ones(*train.shape[:-1], 1)], -1))  # [sum c k X, sum c k]
        d = s.shape[-1]
        grad_s = t[..., :d] - t[..., d:] * s
        if g_jac is not None:
            grad_s = grad_s - mu.unsqueeze(-1) * g_jac
        return grad_s, None, None, None, None, None, None, None, None


def se_query(
    s: Tensor,
    train: Tensor,
    train_sq: Tensor,
    alpha: Tensor,
    outputscale: Tensor,
    chol: Tensor,
    basis: Tensor | None,
    want_jac: bool = True,
    want_var: bool = True,
) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """Posterior mean, mean gradient and latent variance of ``p`` SE GPs (standardised units).

    Args:
        s: ``p x Q x d`` queries scaled by the lengthscales (differentiable).
        train: ``p x N x d`` scaled training inputs; train_sq: ``p x N`` their squared norms.
        alpha: ``p x N`` ``(K + s^2 I)^-1 y``; outputscale: ``p``.
        chol: ``p x N x N`` lower Cholesky factor of ``K + s^2 I`` (used when ``basis`` is None).
        basis: ``p x N x r`` low-rank variance basis ``W`` or None for the exact variance.
        want_jac, want_var: skip the gradient / the variance when not needed.

    Returns:
        ``mu`` (``p x Q``), ``dmu/ds`` (``p x Q x d`` or None), ``s_f - k^T (K + s^2 I)^-1 k`` (``p x Q`` or None,
        not clamped at 0).
    """
    return _SEQuery.apply(s, train, train_sq, alpha, outputscale, chol, basis, want_jac, want_var)


def se_query_constants(train: Tensor, train_sq: Tensor, alpha: Tensor, outputscale: Tensor, basis: Tensor | None,
                       want_jac: bool) -> tuple[Tensor, Tensor]:
    """``(x_aug, cols)``: the training side of the log-kernel matmul (``p x N x (d+2)``) and the columns
    ``[alpha, alpha X, W]`` (``p x N x (1 [+ d] [+ r])``) the kernel block is multiplied with. They depend on the
    GP only, so a caller that queries many times (the MPC, hundreds of times per control step) builds them once."""
    x_aug = _train_factor(train, train_sq, outputscale)
    cols = [alpha.unsqueeze(-1)]
    if want_jac:
        cols.append(alpha.unsqueeze(-1) * train)
    if basis is not None:
        cols.append(basis)
    return x_aug.contiguous(), torch.cat(cols, -1).contiguous()


#: largest kernel block (``p x Q x N`` entries) one no-graph query writes at once: 2e6 float64 (16 MB) stays in
#: cache, a larger block is memory-bound. Measured (1 thread, N = 800, p = 1): 28,672 queries in one block 137 ms,
#: in blocks of 2,048 rows 35 ms, of 1,024 rows 46 ms
MAX_BLOCK = 2_000_000


def se_query_nograd(s: Tensor, x_aug: Tensor, cols: Tensor, lowrank: bool, outputscale: Tensor, chol: Tensor,
                    want_jac: bool, want_var: bool,
                    workspace: dict | None = None) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """:func:`se_query` without an autograd node, on the factors of :func:`se_query_constants` (built with
    ``want_jac`` and with the basis when ``lowrank``): the same formulas, the MPC's cost-only trial evaluations
    and its linearisation (which differentiate nothing) take half of the small operations. Large query batches
    go in row blocks of at most :data:`MAX_BLOCK` kernel entries.

    ``workspace``: a dict the caller keeps between queries; the kernel block is then written into one reused
    buffer instead of a fresh allocation (a fresh 16 MB block is mapped and zeroed by the OS at every query, which
    made large queries 2-3x slower and their timing erratic). Nothing returned aliases the buffer.
    """
    p, Q, N = s.shape[0], s.shape[1], x_aug.shape[1]
    rows = max(1, MAX_BLOCK // (p * N))
    buf = None
    if workspace is not None:
        size = p * min(Q, rows) * N
        buf = workspace.get(s.dtype)
        if buf is None or buf.numel() < size:
            with torch.inference_mode(False):  # it outlives the query: a normal tensor, writable in either mode
                buf = workspace[s.dtype] = torch.empty(max(size, MAX_BLOCK), dtype=s.dtype, device=s.device)
    if Q > rows:
        parts = [_se_query_block(s[:, i : i + rows], x_aug, cols, lowrank, outputscale, chol, want_jac, want_var, buf)
                 for i in range(0, Q, rows)]
        return tuple(None if part[0] is None else torch.cat(part, 1) for part in zip(*parts, strict=True))
    return _se_query_block(s, x_aug, cols, lowrank, outputscale, chol, want_jac, want_var, buf)


def _se_query_block(s: Tensor, x_aug: Tensor, cols: Tensor, lowrank: bool, outputscale: Tensor, chol: Tensor,
                    want_jac: bool, want_var: bool, buf: Tensor | None) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """One block of :func:`se_query_nograd` (the kernel block written into ``buf`` when given)."""
    d = s.shape[-1]
    if buf is None:
        k = torch.bmm(_query_factor(s), x_aug.mT)
    else:
        k = torch.bmm(_query_factor(s), x_aug.mT, out=buf[: s.shape[0] * s.shape[1] * x_aug.shape[1]]
                      .view(s.shape[0], s.shape[1], x_aug.shape[1]))
    k = k.exp_()
    out = torch.bmm(k, cols)
    mu = out[..., 0]
    jac = out[..., 1 : 1 + d] - mu.unsqueeze(-1) * s if want_jac else None
    var = None
    if lowrank:
        var = outputscale.unsqueeze(-1) - out[..., 1 + (d if want_jac else 0) :].pow(2).sum(-1)
    elif want_var:
        var = outputscale.unsqueeze(-1) - se_reduced(k, None, chol)[0]
    return mu, jac, var
