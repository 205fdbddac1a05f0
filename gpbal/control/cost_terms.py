"""The cost (33) as blocks: each term's value on a plan and its linearisation (:mod:`gpbal.control.residuals`),
side by side in one class.

The sum-of-squares terms: tracking ``||e_theta(i)||^2_Q1``, the balance profile ``||alpha_d(i)||^2_Q_alpha``, the
decisions ``||w||^2_R + ||u_f||^2_R`` (the *stage* blocks, ``i = 0..H``, whose diagonal-weighted squares the
problem sums in one product), the terminal ``||[e_theta, alpha_d](H+1)||^2_P``, ``||alpha_dk||^2_Q2``, and the soft
bounds on ``|alpha_d1|``, on the decisions and on the inputs the plan implies. The others: ``tr(Q1 Sigma(i))`` and
``tr(Q3 Sigma(H+1))`` (the autograd path only: their gradient needs the GP's second derivatives) and
``nu ||Sigma_alpha(k)||`` (an exact gradient, no Gauss-Newton matrix).

A block reads the plan through a :class:`~gpbal.control.plan_context.PlanContext` (the rollout, the shared
quantities such as ``e_theta`` and the plan's inverse-dynamics inputs, each computed once) and gives

- ``value(ctx)``: ``B``, differentiable (the autograd path: L-BFGS, the trials, the checks); stage blocks give
  ``stage(ctx)`` (``B x (H+1) x k``) and ``weights`` (``k``) instead;
- ``linearise(ctx)``: its :class:`~gpbal.control.residuals.Linearised` form on the linearised rollout, or ``None``
  (inactive, or no derivative in the decisions);
- ``add_value(total, ctx)``: ``total`` plus its value, which on the linearised pass a block may take from its
  linearisation (the active rows only).
"""

from __future__ import annotations

import torch
from torch import Tensor

from gpbal.control.plan_context import PlanContext, input_jacobian
from gpbal.control.residuals import (
    Constant,
    GradientOnly,
    Linearised,
    MaskedIdentity,
    MaskedRows,
    RowSubset,
    Weighted,
    Whitened,
)


def excess(u: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """``... x m``: how far ``u`` lies outside ``[lo, hi]`` (each ``m``), 0 inside (the soft bounds' residual)."""
    return (u - hi).clamp_min(0.0) + (lo - u).clamp_min(0.0)


def signed_excess(u: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """:func:`excess` with the sign of the side it lies on: ``d excess^2 / du = 2 signed_excess``."""
    return (u - hi).clamp_min(0.0) - (lo - u).clamp_min(0.0)


class Block:
    """A term of the cost; see the module's text."""

    #: ``k`` diagonal weights of a stage block (``None``: not a stage block)
    weights: Tensor | None = None

    def value(self, ctx: PlanContext) -> Tensor:
        """``B``: this block's value (a stage block's alone; the problem sums the stage blocks in one product)."""
        if self.weights is None:
            raise NotImplementedError
        return (self.stage(ctx).pow(2) @ self.weights).sum(1)

    def stage(self, ctx: PlanContext) -> Tensor:
        """``B x (H+1) x k``: a stage block's residual at the plan's steps ``0..H``."""
        raise NotImplementedError

    def linearise(self, ctx: PlanContext) -> Linearised | GradientOnly | None:
        return None

    def residual(self, ctx: PlanContext) -> tuple[Tensor, Tensor | float] | None:
        """``(r B x k, W)`` with the value ``r^T W r`` (``W``: ``k`` diagonal, ``k x k``, or a scalar), differentiable:
        what the linearisation's products stand for (the checks differentiate it); ``None``: not a square."""
        if self.weights is None:
            return None
        return self.stage(ctx).flatten(1), self.weights.repeat(ctx.H1)

    def add_value(self, total: Tensor, ctx: PlanContext) -> Tensor:
        return total + self.value(ctx)


class Tracking(Block):
    """``sum_i ||e_theta(i)||^2_Q1``, ``i = 0..H`` (``e_theta(0)`` is measured: no derivative)."""

    def __init__(self, q1: Tensor) -> None:
        self.weights, self.sqrt_q = q1, torch.sqrt(q1)

    def stage(self, ctx: PlanContext) -> Tensor:
        return ctx.e[:, :-1]

    def linearise(self, ctx: PlanContext) -> Whitened:
        # Q1 is diagonal: J = sqrt(Q1) S serves the matrix (J^T J) and the gradient (J^T sqrt(Q1) e) alike
        B, D = ctx.B, ctx.D
        J = (ctx.S_theta[1:-1].transpose(0, 1) * self.sqrt_q[:, None]).reshape(B, -1, D)  # B x (H 2m) x D
        return Whitened((ctx.e[:, 1:-1] * self.sqrt_q).reshape(B, -1), J)


class BalanceProfile(Block):
    """``sum_i ||alpha_d(i)||^2_Q_alpha``, ``i = 0..H``: (25b) is linear, so its Jacobian is a constant."""

    def __init__(self, q_alpha: Tensor) -> None:
        self.weights, self.Qa = q_alpha, torch.diag(q_alpha)

    def stage(self, ctx: PlanContext) -> Tensor:
        return ctx.ad[:, :-1]

    def linearise(self, ctx: PlanContext) -> Constant:
        H1 = ctx.H1

        def grad_map() -> Tensor:  # H 2n x D: Q_alpha S_ad(i) stacked over the stage states i = 1..H
            S = ctx.S_ad[1:-1]
            return (self.Qa @ S).reshape(-1, S.shape[-1])

        def gram() -> Tensor:
            S = ctx.S_ad[1:-1]
            return torch.einsum("tid,ij,tje->de", S, self.Qa, S)

        return Constant(ctx.ad[:, 1:-1].reshape(ctx.B, -1), lambda r: r @ ctx.cached(("profile_grad", H1), grad_map),
                        gram, ("profile", H1))


class Effort(Block):
    """``sum_i ||w(i)||^2_R + ||u_f(i)||^2_R``: the decisions' own Jacobian is the identity."""

    def __init__(self, r_dec: Tensor) -> None:
        self.weights = r_dec

    def stage(self, ctx: PlanContext) -> Tensor:
        return ctx.dec

    def linearise(self, ctx: PlanContext) -> Constant:
        B, D, H1 = ctx.B, ctx.D, ctx.H1
        return Constant(ctx.dec, lambda r: (r * self.weights).reshape(B, D),
                        lambda: torch.diag(self.weights.repeat(H1)), ("effort", H1))


class Terminal(Block):
    """``||z(H+1)||^2_P`` with ``z = [e_theta, alpha_d]`` (``e_theta`` in the terminal frame) and the Riccati (or
    given) weight ``P`` (``(2m+2n)`` square, set when the MPC's terminal weight is)."""

    def __init__(self) -> None:
        self.P: Tensor | None = None

    def value(self, ctx: PlanContext) -> Tensor:
        z = ctx.z_end
        return (z @ self.P * z).sum(1)

    def residual(self, ctx: PlanContext) -> tuple[Tensor, Tensor]:
        return ctx.z_end, self.P

    def linearise(self, ctx: PlanContext) -> Weighted:
        S_end = ctx.S_theta[-1]
        if ctx.R is not None:
            S_end = ctx.R @ S_end
        S_z = torch.cat([S_end, ctx.S_ad[-1].expand(ctx.B, -1, -1)], dim=1)
        return Weighted(ctx.z_end, S_z, self.P)


class StartProfile(Block):
    """``||alpha_dk||^2_Q2``: ``alpha_dk`` is the previous plan's (not a decision), so it has no derivative."""

    def __init__(self, q2: Tensor) -> None:
        self.q2 = q2

    def value(self, ctx: PlanContext) -> Tensor:
        return ctx.alpha_dk.pow(2) @ self.q2

    def residual(self, ctx: PlanContext) -> tuple[Tensor, Tensor]:
        return ctx.alpha_dk, self.q2


class ProfileBound(Block):
    """``weight sum_i (|alpha_d1(i)| - alpha_d_max)_+^2`` over the plan's states ``0..H+1``."""

    def __init__(self, alpha_d_max: float, weight: float, n: int) -> None:
        self.alpha_d_max, self.weight, self.n = alpha_d_max, weight, n

    def _excess(self, ctx: PlanContext) -> Tensor:
        return ctx.shared(("ad_excess", self), lambda: (ctx.ad[..., : self.n].abs() - self.alpha_d_max).clamp_min(0.0))

    def value(self, ctx: PlanContext) -> Tensor:
        return self.weight * self._excess(ctx).pow(2).sum((1, 2))

    def residual(self, ctx: PlanContext) -> tuple[Tensor, float]:
        return self._excess(ctx).flatten(1), self.weight

    def linearise(self, ctx: PlanContext) -> MaskedRows | None:
        ex = self._excess(ctx)
        active = ex > 0
        if not bool(active.any()):
            return None
        n, H1 = self.n, ctx.H1

        def outer() -> Tensor:  # (H+2) n x D^2: S_ad(i)_j^T S_ad(i)_j per state and balance coordinate
            S1 = ctx.S_ad[:, :n]
            return torch.einsum("tid,tie->tide", S1, S1).reshape(S1.shape[0] * n, -1)

        return MaskedRows(torch.sign(ctx.ad[..., :n]) * ex, active, ctx.S_ad[:, :n],
                          ctx.cached(("bound_outer", H1), outer), self.weight)


class DecisionBound(Block):
    """``weight ||excess(dec, lo, hi)||^2``: the decisions kept in the GPs' data box."""

    def __init__(self, lo: Tensor, hi: Tensor, weight: float) -> None:
        self.lo, self.hi, self.weight = lo, hi, weight

    def value(self, ctx: PlanContext) -> Tensor:
        return self.weight * excess(ctx.dec, self.lo, self.hi).pow(2).sum((1, 2))

    def residual(self, ctx: PlanContext) -> tuple[Tensor, float]:
        return excess(ctx.dec, self.lo, self.hi).flatten(1), self.weight

    def linearise(self, ctx: PlanContext) -> MaskedIdentity:
        return MaskedIdentity(signed_excess(ctx.dec, self.lo, self.hi).reshape(ctx.B, ctx.D), self.weight)


class InputBound(Block):
    """``weight ||excess(u, lo, hi)||^2`` of the implied inputs ``u = [u_d, u_f]`` along the plan (16)-(17).

    Linearised, the Jacobian query and ``J_u`` (a ``B x (H+1) m x D`` tensor) are paid only for the problems whose
    plan leaves the bounds somewhere (in closed loop few of them), and its value is summed over those rows."""

    def __init__(self, lo: Tensor, hi: Tensor, weight: float) -> None:
        self.lo, self.hi, self.weight = lo, hi, weight

    def value(self, ctx: PlanContext) -> Tensor:
        return self.weight * excess(ctx.implied_inputs, self.lo, self.hi).pow(2).sum((1, 2))

    def residual(self, ctx: PlanContext) -> tuple[Tensor, float]:
        return excess(ctx.implied_inputs, self.lo, self.hi).flatten(1), self.weight

    def linearise(self, ctx: PlanContext) -> RowSubset | None:
        return ctx.shared(("input_bound", self), lambda: self._active_rows(ctx))

    def add_value(self, total: Tensor, ctx: PlanContext) -> Tensor:
        if not ctx.linearised:
            return super().add_value(total, ctx)
        lin = self.linearise(ctx)
        return total if lin is None else total.index_add(0, lin.rows, self.weight * lin.r.pow(2).sum((1, 2)))

    def _active_rows(self, ctx: PlanContext) -> RowSubset | None:
        u_res = signed_excess(ctx.implied_inputs, self.lo, self.hi)
        active = u_res != 0
        rows = active.flatten(1).any(1).nonzero().squeeze(1)
        if not rows.numel():
            return None
        dec, z, S_theta = ctx.dec, ctx.z, ctx.S_theta
        if rows.numel() < ctx.B:
            dec, z, S_theta, u_res, active = dec[rows], z[rows], S_theta[:, rows], u_res[rows], active[rows]
        J_u = input_jacobian(ctx.model, dec, z, S_theta, ctx.S_ad) * active.unsqueeze(-1).to(dec.dtype)
        return RowSubset(rows, u_res, J_u, self.weight, ctx.B)


class _CovarianceBlock(Block):
    """A ``tr(Q Sigma)`` term: part of the autograd path's cost only (the linearised pass has no ``Sigma``)."""

    def add_value(self, total: Tensor, ctx: PlanContext) -> Tensor:
        return total if ctx.sigma is None else total + self.value(ctx)


class StageCovariance(_CovarianceBlock):
    """``sum_i tr(Q1 Sigma(i))``, ``i = 0..H`` (27b)."""

    def __init__(self, Q1: Tensor) -> None:
        self.Q1 = Q1

    def value(self, ctx: PlanContext) -> Tensor:
        return torch.einsum("ij,btji->b", self.Q1, ctx.sigma[:, :-1])


class TerminalCovariance(_CovarianceBlock):
    """``tr(P_theta Sigma(H+1))`` in the terminal frame, ``P_theta`` the terminal weight's ``e_theta`` block."""

    def __init__(self, terminal: Terminal, m: int) -> None:
        self.terminal, self.m = terminal, m

    def value(self, ctx: PlanContext) -> Tensor:
        sig_end = ctx.sigma[:, -1] if ctx.R is None else ctx.R @ ctx.sigma[:, -1] @ ctx.R.mT
        return torch.einsum("ij,bji->b", self.terminal.P[: 2 * self.m, : 2 * self.m], sig_end)


class Variance(Block):
    """``nu ||Sigma_alpha||``: gp_alpha's variance at the plan's inputs (``horizon="step"``: ``z(0)``, which ``w(k)``,
    ``u_f(k)`` move; ``"sum"``: ``z(0..H)``), its largest output's; ``scale="prior"`` divides by gp_alpha's prior
    variance. Linearised (``"step"`` only): the model's closed-form variance Jacobian in ``z(0)``'s last ``m``
    columns, which move one for one with ``(w(k), u_f(k))`` (``v(k) = w(k) - const``)."""

    def __init__(self, model, nu: float, horizon: str, scale: str, m: int) -> None:
        self.model, self.nu, self.horizon, self.scale, self.m = model, nu, horizon, scale, m

    def penalty(self, z: Tensor) -> Tensor:
        """``B``: ``||Sigma_alpha||`` without ``nu`` from the plan inputs ``z`` (``B x (H+1) x d``)."""
        _, var_a = self.model.kappa(z[:, 0] if self.horizon == "step" else z)
        if self.scale == "prior":
            var_a = var_a / self.model.kappa_prior_variance()
        pen = var_a.max(dim=-1).values
        return pen if self.horizon == "step" else pen.sum(dim=1)

    def value(self, ctx: PlanContext) -> Tensor:
        return self.nu * self.penalty(ctx.z)

    def linearise(self, ctx: PlanContext) -> GradientOnly | None:
        if not ctx.with_gradient:
            return None
        return ctx.shared(("variance", self), lambda: self._gradient(ctx))

    def add_value(self, total: Tensor, ctx: PlanContext) -> Tensor:
        return total + self.nu * self.linearise(ctx).value if ctx.linearised else super().add_value(total, ctx)

    def _gradient(self, ctx: PlanContext) -> GradientOnly:
        var, jac = self.model.kappa_variance_jacobian(ctx.z[:, 0])  # B x n, B x n x d
        if self.scale == "prior":
            prior = self.model.kappa_prior_variance()
            var, jac = var / prior, jac / prior.unsqueeze(-1)
        pen, j = var.max(dim=-1)
        return GradientOnly(self.nu * jac[torch.arange(ctx.B), j, -self.m :], slice(0, self.m), pen)


class Outside(Block):
    """A :class:`~gpbal.control.blocks.CostBlock` added from outside: ``weight ||r||^2`` with its own Jacobian."""

    def __init__(self, block) -> None:
        self.block = block

    def value(self, ctx: PlanContext) -> Tensor:
        return self.block.weight * self.block.residual(ctx.plan_path()).pow(2).sum(-1)

    def residual(self, ctx: PlanContext) -> tuple[Tensor, float]:
        return self.block.residual(ctx.plan_path()), self.block.weight

    def linearise(self, ctx: PlanContext) -> Weighted:
        path = ctx.plan_path(with_sensitivities=True)
        return Weighted(self.block.residual(path), self.block.jacobian(path), self.block.weight)
