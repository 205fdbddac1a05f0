"""The Gauss-Newton matrix of the MPC cost (33): the curvature :func:`gpbal.control.newton.batched_gauss_newton`
uses, from the linearised rollout.

Every mean-path term of the cost is a weighted sum of squares of quantities the rollout computes (tracking
errors, the balance profile, inputs, the terminal error, the active soft-bound excesses), so ``2 J^T W J``
with ``J`` the sensitivities of those quantities to the decisions approximates its Hessian. The class is a mixin
of :class:`gpbal.control.mpc.GPMPC` (it reads the MPC's model, weights and rollout helpers).
"""

from __future__ import annotations

import torch
from torch import Tensor


def excess(u: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """``... x m``: how far ``u`` lies outside ``[lo, hi]`` (each ``m``), 0 inside (the soft bounds' residual)."""
    return (u - hi).clamp_min(0.0) + (lo - u).clamp_min(0.0)


class GaussNewtonCurvature:
    """``gauss_newton_matrix`` and its decision-independent pieces (cached per horizon in ``self._cache``)."""

    def _alpha_d_sensitivity(self, H1: int) -> Tensor:
        """``(H+2) x 2n x D``: ``d alpha_d(i) / d dec``; (25b) is linear and fixed, so this is computed once."""
        m, n = self.m, self.n
        key = ("sad", H1)
        if key not in self._cache:
            S = torch.zeros(H1 + 1, 2 * n, H1 * m, dtype=torch.float64)
            for i in range(H1):
                S[i + 1] = self.Fn @ S[i]
                S[i + 1, :, i * m : i * m + n] += self.Gn
            self._cache[key] = S
        return self._cache[key]

    def gauss_newton_matrix(self, flat: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor,
                            ref: Tensor) -> Tensor:
        """Gauss-Newton matrix ``2 J^T W J`` (``B x D x D``) of the cost's mean-path terms at ``flat`` (``B x D``).

        ``J`` stacks the sensitivities of the predicted mean (27a), of ``alpha_d`` (25b) and of the inputs to the
        decisions, from the linearised rollout ``dmu(i+1) = F dmu(i) + G (J_theta dmu + J_alpha dalpha_d +
        J_w dw + J_uf du_f)``; ``W`` holds ``Q1``, ``Q_alpha``, ``R``, the terminal weight and the active soft
        bounds. The covariance terms and ``nu ||Sigma_alpha||`` are left out of the matrix (they are ~1e-4 of
        the cost) but not out of the gradient the solver uses.

        Args:
            flat: ``B x (H+1)m`` decisions; theta0: ``B x 2m``; alpha0, alpha_dk: ``B x 2n``;
                ref: ``B x (H+2) x 2m``.
        """
        s, m, n = self.s, self.m, self.n
        B = flat.shape[0]
        dec = flat.reshape(B, -1, m)
        H1, D = dec.shape[1], flat.shape[1]
        S_ad = self._alpha_d_sensitivity(H1)
        mu, ad = theta0, alpha_dk
        S_mu = flat.new_zeros(B, 2 * m, D)
        mus, ads, S_mus = [mu], [ad], [S_mu]
        for i in range(H1):
            w, u_f = dec[:, i, :n], dec[:, i, n:]
            acc, J = self.model.mean_jacobian(torch.cat([mu, ad, w, u_f], dim=1))
            d_acc = J[..., : 2 * m] @ S_mu + J[..., 2 * m : 2 * m + 2 * n] @ S_ad[i]
            d_acc[..., i * m : (i + 1) * m] += J[..., 2 * m + 2 * n :]
            S_mu = self.Fm @ S_mu + self.Gm @ d_acc
            mu, ad = self._advance(mu, ad, acc, w)
            mus.append(mu)
            S_mus.append(S_mu)
            ads.append(ad)
        q1 = torch.sqrt(torch.diagonal(self.Q1))
        J_stage = torch.cat([q1[:, None] * S for S in S_mus[1:-1]], dim=1)  # B x 2mH x D (states 1..H)
        Hm = J_stage.mT @ J_stage
        S_end = S_mus[-1]
        R = self.terminal_frame(ref[:, -1]) if self.terminal_frame is not None else None
        if R is not None:
            S_end = R @ S_end
        S_z = torch.cat([S_end, S_ad[-1].expand(B, -1, -1)], dim=1)
        Hm = Hm + S_z.mT @ self.P_terminal @ S_z + self._constant_curvature(H1)
        # Active soft bounds on |alpha_d1| (states 0..H+1 of the plan; state 0 has no sensitivity).
        active = (torch.stack(ads, 1)[..., :n].abs() > s.alpha_d_max).to(flat.dtype)  # B x (H+2) x n
        S1 = S_ad[:, :n]  # (H+2) x n x D
        Hm = Hm + s.alpha_d_weight * torch.einsum("bti,tid,tie->bde", active, S1, S1)
        if self.dec_bounds is not None:
            Hm = Hm + s.input_weight * torch.diag_embed((excess(dec, *self.dec_bounds) > 0).to(flat.dtype)
                                                        .reshape(B, D))
        if self.u_bounds is not None:
            z = self._plan_inputs(dec, torch.stack(mus[:-1], 1), torch.stack(ads[:-1], 1), theta0, alpha0, alpha_dk)
            Hm = Hm + s.input_weight * self._input_curvature(dec, z, S_mus, S_ad)
        return 2.0 * Hm

    def _input_curvature(self, dec: Tensor, z: Tensor, S_mus: list[Tensor], S_ad: Tensor) -> Tensor:
        """``B x D x D``: ``J_u^T diag(active) J_u`` of the implied-input bound (see :meth:`cost`), at decisions
        ``dec`` (``B x (H+1) x m``) with plan inputs ``z`` (:meth:`_plan_inputs`) and state sensitivities."""
        m, n = self.m, self.n
        B, H1 = dec.shape[:2]
        D = H1 * m
        kap, Jk = self.model.kappa_mean_jacobian(z)  # B x H1 x n, B x H1 x n x d
        active = (excess(self._implied_inputs(z, kap, dec), *self.u_bounds) > 0).to(dec.dtype)  # B x H1 x m
        J_u = dec.new_zeros(B, H1, m, D)
        for i in range(H1):
            cols = slice(i * m, (i + 1) * m)
            # u_d(i) = v(i) + kappa(theta(i), alpha(i), v(i), u_f(i)); dv(i)/dw(i) = 1; alpha(0) is measured.
            J_ud = Jk[:, i, :, : 2 * m] @ S_mus[i]
            if i > 0:
                J_ud = J_ud + Jk[:, i, :, 2 * m : 2 * m + 2 * n] @ S_ad[i]
            J_ud[..., cols] += Jk[:, i, :, 2 * m + 2 * n :]
            J_ud[..., i * m : i * m + n] += torch.eye(n, dtype=dec.dtype)
            J_u[:, i, :n] = J_ud
            J_u[:, i, n:, i * m + n : (i + 1) * m] = torch.eye(m - n, dtype=dec.dtype)
        J_u = J_u * active.unsqueeze(-1)
        return torch.einsum("btid,btie->bde", J_u, J_u)

    def _constant_curvature(self, H1: int) -> Tensor:
        """``D x D``: the decision-independent part, ``sum_i S_ad(i)^T Q_alpha S_ad(i) + R``."""
        key = ("const", H1)
        if key not in self._cache:
            S = self._alpha_d_sensitivity(H1)[1:-1]  # stage states 1..H
            r = torch.tensor([self.s.r_w] * self.n + [self.s.r_uf] * (self.m - self.n), dtype=torch.float64)
            self._cache[key] = torch.einsum("tid,ij,tje->de", S, self.Qa, S) + torch.diag(r.repeat(H1))
        return self._cache[key]
