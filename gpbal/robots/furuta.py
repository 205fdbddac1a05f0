"""Furuta pendulum (Quanser SRV02 + ROTPEN), paper Appendix II.A.

State ``x = [theta, theta_dot, alpha, alpha_dot]`` (m = n = 1), alpha = 0 upright; input ``u = u_d = V_m``
(motor voltage). The internal plant state is ``x`` itself.

Dynamics (1) with D, H of Appendix II.A. The paper folds the motor into ``B u`` and the back-EMF into
``H1``; here the motor is explicit, as in Quanser's ``ROTPEN_ABCD_eqns.m``::

    tau = eta * k_g k_t (V_m - k_g k_m theta_dot) / R_m - B_eq theta_dot - tau_c tanh(theta_dot / w_c)

with ``eta = 1``, ``J_eq = B_eq = tau_c = 0`` in the nominal model; the mismatch presets switch the gearbox
efficiency, gearbox inertia/damping and Coulomb friction on in the plant (DESIGN.md §3).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.robots.base import Robot
from gpbal.robots.furuta_params import FURUTA, FURUTA_MISMATCH, FurutaParams  # noqa: F401 (re-exported)
from gpbal.robots.lagrangian import OneInputLagrangian

G = 9.81
#: bem: residual tolerance (relative to 1 + |l_r z|, m/s^2) and iteration cap (bisection alone needs ~45)
BEM_TOL = 1e-12
BEM_MAX_ITER = 100


#: The twin's parameters: ``name: (low, high, source)``, the physical range the calibration searches
#: (DESIGN.md §3; Quanser "SRV02 User Manual" / "SRV02 Rotary Pendulum Workbook", the paper's ref. [41]).
FURUTA_TWIN_RANGES: dict[str, tuple[float, float, str]] = {
    "eta": (0.55, 1.0, "SRV02 manual: gearbox x motor efficiency eta_g eta_m = 0.90 x 0.69 = 0.62; 1 in the "
                       "ROTPEN model the EIC uses"),
    "J_eq": (0.0, 2.08e-3, "SRV02 manual: gearbox + motor inertia at the load, 2.08e-3 kg m^2 (high gear); "
                           "the ROTPEN model leaves it out"),
    "B_eq": (0.0, 0.015, "SRV02 manual: viscous damping at the load, 0.004 (measured) to 0.015 N m s/rad"),
    "tau_c": (0.0, 0.08, "Coulomb friction at the load: the SRV02 motor's no-load current (~0.15 A) x k_t x k_g "
                         "is ~0.08 N m"),
    "deadzone": (0.0, 0.3, "voltage below which the SRV02 does not start (stiction of motor brushes and gears, "
                           "amplifier offset): a few tenths of a volt"),
    "ud_dist_std": (0.0, 0.5, "torque ripple of the 70:1 spur gears and brush motor, cable drag, referred to the "
                              "motor voltage (V)"),
    "alpha_dist_std": (0.0, 2.0, "disturbance on the pendulum (encoder cable, air, base vibration, the "
                                 "unmodelled joint play): 2 rad/s^2 is ~1e-2 N m on J = 4.8e-3 kg m^2"),
    "alpha_bias_std": (0.0, 0.009, "the upright zero of the pendulum encoder, set by hand from the hanging "
                                   "position: within +-0.5 deg"),
    "stiction": (0.0, 0.6, "breakaway of the SRV02 at rest (static friction of brushes and gears, 1-1.5x the "
                           "Coulomb level): 1.5 x tau_c's 0.08 N m referred to volts, tau R_m / (k_g k_t) = 0.58 V"),
    "backlash": (0.0, 0.0087, "play of the SRV02's spur-gear train at the arm: a few tenths of a degree for an "
                              "instrument gearhead (Quanser gives no figure; 0.5 deg bounds it)"),
    "delay_s": (0.0, 0.02, "computation + amplifier delay: at most one 20 ms sample (DESIGN.md §3)"),
    "u_max": (5.0, 10.0, "amplifier / DAC limit: the Q2/Q8 DAC's 10 V; the paper bounds |V_m| <= 5 V"),
}


class FurutaModel(OneInputLagrangian):
    """Furuta pendulum dynamics for one parameter set; batched over ``B``."""

    def __init__(self, params: FurutaParams) -> None:
        self.p = params

    # -- Lagrangian terms of Appendix II.A ---------------------------------------------------------------
    def _terms(self, x: Tensor) -> tuple[Tensor, ...]:
        p = self.p
        th_d, al, al_d = x[:, 1], x[:, 2], x[:, 3]
        s, c = torch.sin(al), torch.cos(al)
        D1 = p.m_p * p.l_r**2 + 0.25 * p.m_p * p.l_p**2 * s**2 + p.J_r + p.J_eq
        D2 = torch.full_like(al, p.J_p + 0.25 * p.m_p * p.l_p**2)
        D3 = -0.5 * p.m_p * p.l_p * p.l_r * c
        H1 = 0.5 * p.m_p * p.l_p**2 * th_d * al_d * s * c + 0.5 * p.m_p * p.l_p * p.l_r * al_d**2 * s + p.d_r * th_d
        H2 = -0.25 * p.m_p * p.l_p**2 * c * s * th_d**2 + p.d_p * al_d - 0.5 * p.m_p * p.l_p * G * s
        return D1, D2, D3, H1, H2

    def actuation(self, theta_dot: Tensor, V: Tensor) -> Tensor:
        """Base torque from voltage ``V`` (``B``) at base speed ``theta_dot`` (``B``)."""
        p = self.p
        tau = p.eta * p.k_g * p.k_t * (V - p.k_g * p.k_m * theta_dot) / p.R_m - p.B_eq * theta_dot
        if p.tau_c > 0:
            tau = tau - p.tau_c * torch.tanh(theta_dot / 0.05)
        return tau

    @property
    def motor_damping(self) -> float:
        """The motor's speed-torque slope at the load (N m s/rad): back-EMF ``eta k_g^2 k_t k_m / R_m`` plus
        ``B_eq`` (the rig's backlash: how fast the motor side crosses the gear gap)."""
        p = self.p
        return p.eta * p.k_g**2 * p.k_t * p.k_m / p.R_m + p.B_eq

    def inverse_actuation(self, theta_dot: Tensor, tau: Tensor) -> Tensor:
        """Inverse of :meth:`actuation`: the voltage that produces ``tau`` (``B``)."""
        p = self.p
        tau_m = tau + p.B_eq * theta_dot
        if p.tau_c > 0:
            tau_m = tau_m + p.tau_c * torch.tanh(theta_dot / 0.05)
        return tau_m * p.R_m / (p.eta * p.k_g * p.k_t) + p.k_g * p.k_m * theta_dot

    def bem(self, x: Tensor, z_f: Tensor) -> tuple[Tensor, Tensor]:
        """Root of ``D3(alpha) z_f + H2(alpha, alpha_dot = 0, theta_dot) = 0`` on ``(-pi/2, pi/2)``.

        Divided by ``-m_p l_p / 2``: ``g(a) = l_r z cos a + (l_p/2) sin a cos a theta_dot^2 + g sin a``; divided
        further by ``cos a``, ``h(a) = l_r z + (l_p/2) theta_dot^2 sin a + g tan a`` is strictly increasing on
        ``(-pi/2, pi/2)`` (``h' = (l_p/2) theta_dot^2 cos a + g / cos^2 a > 0``) and runs from ``-inf`` to
        ``+inf``: exactly one root. Safeguarded Newton on ``h`` inside a shrinking bracket (a step that leaves
        the bracket is replaced by bisection) converges for every finite input; the residual is checked.

        Args:
            x: ``B x 4`` paper coordinates (only ``theta_dot`` is used); z_f: ``B x 1`` desired ``theta_ddot``.

        Returns:
            ``alpha_e`` (``B x 1``) and an empty ``u_f`` (``B x 0``).
        """
        p = self.p
        z, w2 = z_f[:, 0], x[:, 1] ** 2
        a = torch.atan(-p.l_r * z / G)  # exact root when theta_dot = 0
        edge = math.pi / 2 * (1 - 1e-12)
        lo, hi = torch.full_like(a, -edge), torch.full_like(a, edge)

        def h(a: Tensor) -> Tensor:
            return p.l_r * z + 0.5 * p.l_p * w2 * torch.sin(a) + G * torch.tan(a)

        tol = BEM_TOL * (1 + p.l_r * z.abs())
        for _ in range(BEM_MAX_ITER):
            r = h(a)
            done = (r.abs() <= tol) | ~torch.isfinite(r)
            if bool(done.all()):
                break
            lo, hi = torch.where(r < 0, a, lo), torch.where(r > 0, a, hi)
            step = a - r / (0.5 * p.l_p * w2 * torch.cos(a) + G / torch.cos(a) ** 2)
            # a converged entry stays put, so each root is independent of what else is in the batch
            a = torch.where(done, a, torch.where((step > lo) & (step < hi), step, 0.5 * (lo + hi)))
        else:
            r = h(a)
            bad = torch.isfinite(z) & torch.isfinite(w2) & ~(r.abs() <= tol)
            if bool(bad.any()):
                raise RuntimeError(f"FurutaModel.bem did not converge: residual {float(r[bad].abs().max()):.3g} "
                                   f"after {BEM_MAX_ITER} iterations")
        a = torch.where(torch.isfinite(z) & torch.isfinite(w2), a, math.nan)  # no equilibrium of a NaN
        return a.unsqueeze(1), z_f.new_zeros(z_f.shape[0], 0)

    def potential(self, x: Tensor) -> Tensor:
        """Potential energy (``B``), zero with the pendulum horizontal."""
        return 0.5 * self.p.m_p * self.p.l_p * G * torch.cos(x[:, 2])


class Furuta(Robot):
    """The Furuta pendulum robot: plant with mismatch, vendor model, encoders (4096 counts/rev)."""

    name, m, n = FURUTA.name, FURUTA.m, FURUTA.n
    theta_metric = ("rmse_theta_deg", 180.0 / math.pi)
    alpha_metric = ("rmse_alpha_deg", 180.0 / math.pi)
    x0_std = (0.05, 0.05, 0.03, 0.05)  # theta, theta_dot, alpha, alpha_dot
    gp_inputs = ("theta_dot", "alpha", "alpha_dot", "alpha_ddot")  # the dynamics do not depend on theta
    twin_ranges = FURUTA_TWIN_RANGES

    def __init__(self, mismatch: str = "none", params: dict | None = None, encoder_counts: int = 4096) -> None:
        nominal, plant, self.delay_s, self.rig = FURUTA.parameters(mismatch, params)
        self.mismatch = mismatch
        self.params = nominal
        self.nominal = FurutaModel(nominal)
        self.plant = FurutaModel(plant)
        self.spec = FURUTA.spec
        self.u_low = torch.tensor([-nominal.u_max], dtype=torch.float64)
        self.u_high = torch.tensor([nominal.u_max], dtype=torch.float64)
        self.fall_angle = math.pi / 2
        res = 2 * math.pi / encoder_counts if encoder_counts > 0 else 0.0
        self.angle_resolution = torch.tensor([res, res], dtype=torch.float64)

    def clip_input(self, u: Tensor) -> Tensor:
        """The amplifier's limit is the plant's (``u_max``; the vendor model's unless a preset changes it)."""
        return u.clamp(-self.plant.p.u_max, self.plant.p.u_max)

    def to_x(self, s: Tensor) -> Tensor:
        return s

    def from_x(self, x: Tensor) -> Tensor:
        return x
