"""Cart-pole: Quanser IP02 linear servo cart with the long (24-inch) single pendulum.

State ``x = [x_c, x_c_dot, alpha, alpha_dot]`` (m = n = 1): cart position (m, the actuated ``theta``) and pole
angle (rad, the unactuated ``alpha``, 0 upright, positive leaning towards +x_c); input ``u = u_d = V_m``
(motor voltage). The internal plant state is ``x`` itself.

Lagrangian of a rigid pole (mass ``M_p``, centre of mass ``l_p`` above the pivot, inertia ``J_p`` about it) on
a cart of lumped mass ``M_eq``::

    D = [[M_eq + M_p, M_p l_p cos a], [M_p l_p cos a, J_p + M_p l_p^2]]
    H1 = -M_p l_p sin a a_dot^2,   H2 = B_p a_dot - M_p g l_p sin a,   D q_ddot + H = [F, 0]
    F = eta k_g k_t (V_m - k_g k_m x_c_dot / r_mp) / (R_m r_mp) - B_eq x_c_dot - F_c tanh(x_c_dot / w_c)

the Furuta pendulum's structure (:mod:`gpbal.robots.lagrangian`); the balance manifold has the closed form
``tan alpha_e = z_f / g``.

Parameters (:class:`CartPoleParams` defaults) are Quanser's: ``config_ip02.m`` (motor ``R_m = 2.6``,
``k_t = k_m = 7.67e-3``, rotor ``J_m = 3.9e-7``, planetary gearbox ``k_g = 3.71``, pinion ``r_mp = 6.35 mm``,
cart ``M_c = 0.57 kg`` and ``B_eq = 4.3 N s/m`` without its extra weight, ``eta_g = eta_m = 1``; encoders
22.7485 um/count on the cart, 2 pi / 4096 on the pole) and ``config_sp.m`` for ``LONG_24IN`` (``M_p = 0.230``,
``L_p = 0.6413``, ``l_p = 0.3302``, ``J_p = M_p L_p^2 / 12``, ``B_p = 0.0024``). As ``setup_ip02_sip.m`` does,
the cart mass is lumped with the rotor inertia seen at the pinion, ``M_eq = M_c + k_g^2 J_m / r_mp^2``. The
track's travel (0.814 m) is not modelled: the references stay well inside it.

Mismatch presets (:data:`CARTPOLE_MISMATCH`) follow the Furuta's: the vendor model takes ``eta = 1`` and the
unloaded cart; the ``vendor_gap`` plant has the motor/gearbox losses (the SRV02's ``eta_g eta_m = 0.9 x 0.69``
stands in, the IP02 file sets both to 1) and carries the IP02's 0.37 kg cart weight with the ``B_eq = 5.4``
the file gives for it; ``hardware`` adds Coulomb friction on the track and a one-sample actuation delay.

EIC gains (:data:`EIC_GAINS`): the pole's non-minimum-phase zero sits at ``sqrt(M_p g l_p / (J_p + M_p l_p^2))``
~ 4.8 rad/s; ``k0 = 1, k1 = 2`` put both outer poles at -1 rad/s, below it. The inner loop keeps the Furuta's
``k_p = k_d = 5, eps = 0.1`` (poles -14 and -36 rad/s). On ``0.15 sin 2t`` (8 runs x 8 s from the evaluation's
initial spread) these held nominal and ``vendor_gap`` without a fall (RMSE 0.022 / 0.036 m); ``k0 = 2, k1 = 3``
or ``eps >= 0.15`` doubled the ``vendor_gap`` error, and ``k0 = k1 = 4`` fell in every run.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.robots.base import EICGains, Robot
from gpbal.robots.cartpole_params import CARTPOLE, CARTPOLE_MISMATCH, CartPoleParams  # noqa: F401 (re-exported)
from gpbal.robots.lagrangian import OneInputLagrangian

G = 9.81

#: EIC gains (see the module docstring); conf/robot/cartpole.yaml carries the same values.
EIC_GAINS = EICGains(k0=1.0, k1=2.0, k_p=5.0, k_d=5.0, eps=0.1)


_W_C = 0.01  # m/s: speed over which the Coulomb friction's tanh switches sign


class CartPoleModel(OneInputLagrangian):
    """Cart-pole dynamics for one parameter set; batched over ``B``."""

    def __init__(self, params: CartPoleParams) -> None:
        self.p = params

    def _terms(self, x: Tensor) -> tuple[Tensor, ...]:
        """``D1, D2, D3, H1, H2`` of the module docstring, each ``B``."""
        p = self.p
        al, al_d = x[:, 2], x[:, 3]
        s, c = torch.sin(al), torch.cos(al)
        D1 = torch.full_like(al, p.M_eq + p.M_p)
        D2 = torch.full_like(al, p.J_p + p.M_p * p.l_p**2)
        D3 = p.M_p * p.l_p * c
        H1 = -p.M_p * p.l_p * s * al_d**2
        H2 = p.B_p * al_d - p.M_p * p.l_p * G * s
        return D1, D2, D3, H1, H2

    def actuation(self, x_dot: Tensor, V: Tensor) -> Tensor:
        """Force on the cart from voltage ``V`` (``B``) at cart speed ``x_dot`` (``B``)."""
        p = self.p
        F = p.eta * p.k_g * p.k_t * (V - p.k_g * p.k_m * x_dot / p.r_mp) / (p.R_m * p.r_mp) - p.B_eq * x_dot
        if p.F_c > 0:
            F = F - p.F_c * torch.tanh(x_dot / _W_C)
        return F

    def inverse_actuation(self, x_dot: Tensor, F: Tensor) -> Tensor:
        """Inverse of :meth:`actuation`: the voltage that produces ``F`` (``B``)."""
        p = self.p
        F_m = F + p.B_eq * x_dot
        if p.F_c > 0:
            F_m = F_m + p.F_c * torch.tanh(x_dot / _W_C)
        return F_m * p.R_m * p.r_mp / (p.eta * p.k_g * p.k_t) + p.k_g * p.k_m * x_dot / p.r_mp

    def bem(self, x: Tensor, z_f: Tensor) -> tuple[Tensor, Tensor]:
        """``D3(alpha) z_f + H2(alpha, alpha_dot = 0) = 0``: ``tan alpha_e = z_f / g`` (exact, no iteration)."""
        return torch.atan(z_f / G), z_f.new_zeros(z_f.shape[0], 0)

    def potential(self, x: Tensor) -> Tensor:
        """Potential energy (``B``), zero at the pivot's height."""
        return self.p.M_p * G * self.p.l_p * torch.cos(x[:, 2])


class CartPole(Robot):
    """The IP02 cart-pole robot: plant with mismatch, vendor model, encoders."""

    name, m, n = CARTPOLE.name, CARTPOLE.m, CARTPOLE.n
    theta_metric = ("rmse_position_m", 1.0)
    alpha_metric = ("rmse_alpha_deg", 180.0 / math.pi)
    eic_gains = EIC_GAINS
    x0_std = (0.02, 0.02, 0.03, 0.05)  # x_c (m), x_c_dot (m/s), alpha, alpha_dot about the reference at t = 0
    gp_inputs = ("x_c_dot", "alpha", "alpha_dot", "alpha_ddot")  # the dynamics do not depend on x_c

    def __init__(self, mismatch: str = "none", params: dict | None = None) -> None:
        nominal, plant, self.delay_s, self.rig = CARTPOLE.parameters(mismatch, params)
        self.mismatch = mismatch
        self.params = nominal
        self.nominal = CartPoleModel(nominal)
        self.plant = CartPoleModel(plant)
        self.spec = CARTPOLE.spec
        self.u_low = torch.tensor([-nominal.u_max], dtype=torch.float64)
        self.u_high = torch.tensor([nominal.u_max], dtype=torch.float64)
        self.fall_angle = math.pi / 2
        # config_ip02.m: rack pitch 1e-2 / 6.01 m per tooth, 56-tooth position pinion, 4 x 1024 counts per rev
        self.angle_resolution = torch.tensor([1e-2 / 6.01 * 56 / 4096, 2 * math.pi / 4096], dtype=torch.float64)

    def to_x(self, s: Tensor) -> Tensor:
        return s

    def from_x(self, x: Tensor) -> Tensor:
        return x
