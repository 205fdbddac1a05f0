"""Two-degree-of-freedom balance robots with one input (m = n = 1): the Furuta pendulum and the cart-pole.

Both obey ``D(alpha) [theta_ddot, alpha_ddot] + [H1, H2] = [tau(theta_dot, u), 0]`` with a symmetric inertia
matrix ``D = [[D1, D3], [D3, D2]]`` and an actuator map ``tau`` (voltage to torque or force). A subclass gives
``_terms`` (``D1, D2, D3, H1, H2``), the actuator map and its inverse, the potential energy and the balance
manifold; the accelerations, the inverse dynamics (8) and the energy follow here once.
"""

from __future__ import annotations

import abc

import torch
from torch import Tensor

from gpbal.robots.base import DynamicsModel


class OneInputLagrangian(DynamicsModel):
    """State ``x = [theta, theta_dot, alpha, alpha_dot]`` (``B x 4``), input ``u = [u_d]`` (``B x 1``)."""

    m = 1
    n = 1

    @abc.abstractmethod
    def _terms(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """``D1, D2, D3, H1, H2`` at ``x`` (each ``B``)."""

    @abc.abstractmethod
    def actuation(self, theta_dot: Tensor, u: Tensor) -> Tensor:
        """Generalised force on ``theta`` from input ``u`` (``B``) at speed ``theta_dot`` (``B``)."""

    @abc.abstractmethod
    def inverse_actuation(self, theta_dot: Tensor, tau: Tensor) -> Tensor:
        """The input (``B``) that produces ``tau`` (``B``) at ``theta_dot``."""

    @abc.abstractmethod
    def potential(self, x: Tensor) -> Tensor:
        """Potential energy (``B``)."""

    def accelerations(self, x: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """``(theta_ddot, alpha_ddot)``, each ``B``, by solving ``D q_ddot = [tau - H1, -H2]``."""
        D1, D2, D3, H1, H2 = self._terms(x)
        tau = self.actuation(x[:, 1], u[:, 0])
        det = D1 * D2 - D3**2
        return (D2 * (tau - H1) + D3 * H2) / det, (-D3 * (tau - H1) - D1 * H2) / det

    def dynamics(self, s: Tensor, u: Tensor) -> Tensor:
        th_dd, al_dd = self.accelerations(s, u)
        return torch.stack([s[:, 1], th_dd, s[:, 3], al_dd], dim=1)

    def f_theta(self, x: Tensor, u: Tensor) -> Tensor:
        return self.accelerations(x, u)[0].unsqueeze(1)

    def f_alpha(self, x: Tensor, u: Tensor) -> Tensor:
        return self.accelerations(x, u)[1].unsqueeze(1)

    def inverse_alpha(self, x: Tensor, v: Tensor, u_f: Tensor) -> Tensor:
        # Second row: alpha_ddot = (-D3 (tau - H1) - D1 H2) / det  =>  tau = H1 - (det v + D1 H2) / D3; D3 has no
        # zero inside the fall test (|alpha| < pi / 2) for either robot.
        D1, D2, D3, H1, H2 = self._terms(x)
        tau = H1 - ((D1 * D2 - D3**2) * v[:, 0] + D1 * H2) / D3
        return self.inverse_actuation(x[:, 1], tau).unsqueeze(1)

    def energy(self, x: Tensor) -> Tensor:
        """Total mechanical energy (``B``); conserved when damping, back-EMF and input vanish."""
        th_d, al_d = x[:, 1], x[:, 3]
        D1, D2, D3, _, _ = self._terms(x)
        return 0.5 * (D1 * th_d**2 + 2 * D3 * th_d * al_d + D2 * al_d**2) + self.potential(x)
