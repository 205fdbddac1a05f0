"""What the cost's blocks read of one plan: the decisions, the rollout, the reference and the measured start, and
the quantities several blocks share (``e_theta``, the terminal state, the plan's inverse-dynamics inputs ``z``,
gp_alpha's mean along them), each computed once, on first use."""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from typing import Any

import torch
from torch import Tensor

from gpbal.batched import small_matmul
from gpbal.control.blocks import PlanPath
from gpbal.control.inverse_dynamics import virtual_input


class PlanContext:
    """One batch of plans at decisions ``dec``.

    Args:
        dec: ``B x (H+1) x m`` decisions ``[w, u_f]``.
        theta: ``B x (H+2) x 2m`` predicted mean (27a); ad: ``B x (H+2) x 2n`` balance profile (25b).
        ref: ``B x (H+2) x 2m`` reference; theta0: ``B x 2m``; alpha0, alpha_dk: ``B x 2n``.
        model: the :class:`~gpbal.control.models.ControlModel` (gp_alpha's mean and variance).
        gains: ``(k_p, k_d, eps)`` of (17), for ``v(k)``.
        cached: the problem's cache of decision-independent matrices (``cached(key, build)``).
        frame: optional ``theta_d (B x 2m) -> B x 2m x 2m`` rotation of the terminal error.
        sigma: ``B x (H+2) x 2m x 2m`` covariance (27b), when propagated.
        S_theta: ``(H+2) x B x 2m x D`` state sensitivities (the linearised pass), else ``None``.
        S_ad: ``(H+2) x 2n x D`` balance-profile sensitivities (the linearised pass), else ``None``.
        kappa: gp_alpha's mean along ``z`` (``B x (H+1) x n``) when already known.
        with_gradient: the linearised pass wants the gradient (not the matrix only).
    """

    def __init__(self, dec: Tensor, theta: Tensor, ad: Tensor, ref: Tensor, theta0: Tensor, alpha0: Tensor,
                 alpha_dk: Tensor, model, gains: tuple[float, float, float],
                 cached: Callable[[object, Callable[[], Any]], Any], frame=None, sigma: Tensor | None = None,
                 S_theta: Tensor | None = None, S_ad: Tensor | None = None, kappa: Tensor | None = None,
                 with_gradient: bool = True) -> None:
        self.dec, self.theta, self.ad, self.ref = dec, theta, ad, ref
        self.theta0, self.alpha0, self.alpha_dk = theta0, alpha0, alpha_dk
        self.model, self.gains, self.cached, self.frame = model, gains, cached, frame
        self.sigma, self.S_theta, self.S_ad = sigma, S_theta, S_ad
        self.with_gradient = with_gradient
        self.B, self.H1, self.m = dec.shape
        self.D = self.H1 * self.m
        self.n = model.n
        self._kappa = kappa
        self._shared: dict = {}

    @property
    def linearised(self) -> bool:
        """Whether this is the linearised pass (sensitivities known)."""
        return self.S_theta is not None

    def shared(self, key: object, build: Callable[[], Any]) -> Any:
        """``build()``, once per context (what a block's value and its linearisation both need)."""
        if key not in self._shared:
            self._shared[key] = build()
        return self._shared[key]

    @cached_property
    def e(self) -> Tensor:
        """``B x (H+2) x 2m``: the tracking error ``theta - theta_d``."""
        return self.theta - self.ref

    @cached_property
    def R(self) -> Tensor | None:
        """``B x 2m x 2m`` terminal frame at the last reference point, or ``None``."""
        return self.frame(self.ref[:, -1]) if self.frame is not None else None

    @cached_property
    def z_end(self) -> Tensor:
        """``B x (2m+2n)``: the terminal state ``[e_theta(H+1) in the terminal frame, alpha_d(H+1)]``."""
        e_end = self.e[:, -1] if self.R is None else (self.R @ self.e[:, -1].unsqueeze(-1)).squeeze(-1)
        return torch.cat([e_end, self.ad[:, -1]], dim=1)

    @cached_property
    def z(self) -> Tensor:
        """``B x (H+1) x (3m+2n)``: the inverse dynamics' inputs ``z(i)`` along the plan (:func:`plan_inputs`)."""
        return plan_inputs(self.dec, self.theta[:, :-1], self.ad[:, :-1], self.theta0, self.alpha0, self.alpha_dk,
                           self.n, self.gains)

    @property
    def kappa(self) -> Tensor:
        """``B x (H+1) x n``: gp_alpha's mean ``mu_alpha(z)``."""
        if self._kappa is None:
            self._kappa = self.model.kappa_mean(self.z)
        return self._kappa

    @property
    def known_kappa(self) -> Tensor | None:
        """:attr:`kappa` if it was computed (or given), else ``None``."""
        return self._kappa

    @cached_property
    def implied_inputs(self) -> Tensor:
        """``B x (H+1) x m``: ``[u_d, u_f]`` with ``u_d = v + mu_alpha(z)`` (16) (:func:`implied_inputs`)."""
        return implied_inputs(self.z, self.kappa, self.dec, self.n)

    def plan_path(self, with_sensitivities: bool = False) -> PlanPath:
        """The public view of this plan for blocks added from outside."""
        if with_sensitivities:
            return PlanPath(self.dec, self.theta, self.ad, self.ref, S_theta=self.S_theta, S_alpha_d=self.S_ad)
        return PlanPath(self.dec, self.theta, self.ad, self.ref)


def plan_inputs(dec: Tensor, theta: Tensor, ad: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, n: int,
                gains: tuple[float, float, float]) -> Tensor:
    """``B x (H+1) x (3m+2n)``: the inverse dynamics' inputs ``z(i)`` along the plan.

    ``z(0) = (theta(k), alpha(k), v(k), u_f(k))`` with the measured ``alpha(k)`` and ``v(k)`` of (17) (``r = 0``);
    later ``z(i) = (theta(i), alpha_d(i), w(i), u_f(i))``: the plan assumes alpha follows alpha_d, so ``v = w``.
    ``theta``, ``ad``: the predicted states ``0 .. H`` (``B x (H+1) x 2m``, ``B x (H+1) x 2n``); ``gains``:
    ``(k_p, k_d, eps)``.
    """
    e_a = alpha0 - alpha_dk
    v = virtual_input(dec[:, 0, :n], e_a[:, :n], e_a[:, n:], *gains)
    z0 = torch.cat([theta0, alpha0, v, dec[:, 0, n:]], dim=1)
    return torch.cat([z0[:, None], torch.cat([theta[:, 1:], ad[:, 1:], dec[:, 1:]], dim=-1)], dim=1)


def implied_inputs(z: Tensor, kappa: Tensor, dec: Tensor, n: int) -> Tensor:
    """``B x (H+1) x m``: ``[u_d, u_f]`` with ``u_d = v + mu_alpha(z)`` (16), from the plan inputs ``z`` and
    ``kappa = mu_alpha(z)`` (``B x (H+1) x n``)."""
    m = dec.shape[-1]
    return torch.cat([z[..., 2 * m + 2 * n : 2 * m + 3 * n] + kappa, dec[..., n:]], dim=-1)


def input_jacobian(model, dec: Tensor, z: Tensor, S_theta: Tensor, S_ad: Tensor) -> Tensor:
    """``J_u`` (``B x (H+1) x m x D``): the sensitivities of the implied inputs ``u = [u_d, u_f]`` along the plan to
    the decisions ``dec`` (``B x (H+1) x m``), from the plan inputs ``z`` and the state sensitivities ``S_theta``
    (``(H+2) x B x 2m x D``) and ``S_ad`` (``(H+2) x 2n x D``) of the linearised rollout.

    ``u_d(i) = v(i) + kappa(theta(i), alpha(i), v(i), u_f(i))`` with ``dv(i) / dw(i) = 1`` and ``alpha(i) =
    alpha_d(i)`` (``alpha(0)`` is measured, and ``S_ad[0] = 0``): all steps in three batched products.
    """
    m, n = model.m, model.n
    B, H1 = dec.shape[:2]
    Jk = model.kappa_mean_jacobian(z)[1]  # B x H1 x n x d
    J_ud = (small_matmul(Jk[..., : 2 * m], S_theta[:H1].transpose(0, 1))
            + small_matmul(Jk[..., 2 * m : 2 * m + 2 * n], S_ad[:H1]))
    J_u = torch.cat([J_ud, dec.new_zeros(B, H1, m - n, H1 * m)], dim=2)  # B x H1 x m x D
    own = J_u.view(B, H1, m, H1, m).diagonal(dim1=1, dim2=3)  # B x m x m x H1: d u(i) / d dec(i)
    d_own = torch.cat([Jk[..., 2 * m + 2 * n :] + torch.eye(n, m, dtype=dec.dtype),
                       torch.eye(m, dtype=dec.dtype)[n:].expand(B, H1, m - n, m)], dim=2)  # B x H1 x m x m
    own += d_own.permute(0, 2, 3, 1)
    return J_u
