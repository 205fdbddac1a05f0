"""Auxiliary robust input ``r`` of (22) (Lemma 2), switched off by default."""

from __future__ import annotations

import math

import torch
from torch import Tensor


def lemma2_matrices(k_p: float, k_d: float, eps: float, n: int) -> tuple[Tensor, Tensor, Tensor, float, float]:
    """``A`` (19), ``M`` (52), ``P`` solving ``A^T P + P A = -M^{-T} M^{-1}``, and ``lambda_1, lambda_2``.

    Requires ``k_d^2 > 4 k_p > 0`` (A diagonalisable with real eigenvalues).
    """
    if not k_d**2 > 4 * k_p > 0:
        raise ValueError(f"Lemma 2 needs k_d^2 > 4 k_p > 0, got k_p={k_p}, k_d={k_d}")
    root = math.sqrt(k_d**2 - 4 * k_p)
    l1, l2 = (-k_d + root) / 2, (-k_d - root) / 2
    eye, zero = torch.eye(n, dtype=torch.float64), torch.zeros(n, n, dtype=torch.float64)
    A = torch.cat([torch.cat([zero, eye], 1), torch.cat([-(k_p / eps**2) * eye, -(k_d / eps) * eye], 1)])
    M = torch.cat([torch.cat([eps * eye, eps * eye], 1), torch.cat([l1 * eye, l2 * eye], 1)])
    # In the eigenbasis Lambda^T P_a + P_a Lambda = -I gives P_a = diag(-eps / (2 lambda_i)).
    P_a = torch.diag(torch.tensor([-eps / (2 * l1)] * n + [-eps / (2 * l2)] * n, dtype=torch.float64))
    Minv = torch.linalg.inv(M)
    P = Minv.T @ P_a @ Minv
    return A, M, P, l1, l2


class RobustTerm:
    """``r = -rho B^T P e / ||B^T P e||`` outside the boundary layer ``xi``, ``-rho B^T P e / xi`` inside (22).

    ``rho(e, theta) = (c0 + c1 ||e|| + c2 ||e||^2 + beta ||Sigma_alpha^{1/2}||) / lambda_min(A_kappa)``
    (Appendix I-A), with the constants supplied by :mod:`gpbal.theory` estimators or by config.

    Args:
        P: ``2n x 2n`` Lemma 2 matrix; n: unactuated dimension.
        c0, c1, c2, beta, lambda_min_a_kappa, xi: constants of rho and (22).
        variance: callable ``z -> B x n`` gp_alpha variance (for the beta term).
    """

    def __init__(self, P: Tensor, n: int, c0: float, c1: float, c2: float, beta: float,
                 lambda_min_a_kappa: float, xi: float, variance=None) -> None:
        if not lambda_min_a_kappa > 0 or not xi > 0:
            raise ValueError(f"need lambda_min(A_kappa) > 0 and xi > 0, got {lambda_min_a_kappa}, {xi}")
        self.BtP = P[n:, :]  # B^T P with B = [0; I]
        self.n, self.c, self.beta = n, (c0, c1, c2), beta
        self.lam, self.xi, self.variance = lambda_min_a_kappa, xi, variance

    def rho(self, e: Tensor, z: Tensor) -> Tensor:
        """``B`` bound of ``||mu_alpha - kappa_alpha||`` (21)."""
        ne = e.norm(dim=1)
        c0, c1, c2 = self.c
        gp_term = 0.0
        if self.variance is not None and self.beta > 0:
            gp_term = self.beta * self.variance(z).clamp_min(0).sqrt().norm(dim=1)
        return (c0 + c1 * ne + c2 * ne**2 + gp_term) / self.lam

    def __call__(self, e: Tensor, z: Tensor) -> Tensor:
        """``B x n`` robust input for errors ``e`` (``B x 2n``) at inputs ``z``."""
        s = e @ self.BtP.T.to(e)
        ns = s.norm(dim=1, keepdim=True)
        rho = self.rho(e, z)[:, None]
        return torch.where(ns > self.xi, -rho * s / ns.clamp_min(1e-300), -rho * s / self.xi)
