"""The cart-pole's parameters (:class:`CartPoleParams`) and plant presets (:data:`CARTPOLE_MISMATCH`), without
torch (:mod:`gpbal.robots.definition`); :mod:`gpbal.robots.cartpole` holds the dynamics."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from gpbal.robots.definition import RobotDefinition, StateSpec


@dataclass(frozen=True)
class CartPoleParams:
    """Physical parameters (SI). Defaults: Quanser ``config_ip02.m`` (``NO_LOAD``) and ``config_sp.m``
    (``LONG_24IN``)."""

    M_c: float = 0.57  # cart with its three cable connectors
    J_m: float = 3.9e-7  # motor rotor inertia
    k_g: float = 3.71  # planetary gearbox ratio
    r_mp: float = 6.35e-3  # motor pinion radius
    k_t: float = 7.67e-3
    k_m: float = 7.67e-3
    R_m: float = 2.6
    B_eq: float = 4.3  # viscous damping seen at the motor pinion (N s/m)
    M_p: float = 0.230
    L_p: float = 0.6413  # full pole length (with its T-fitting)
    l_p: float = 0.3302  # pivot to centre of mass
    J_p: float = 0.230 * 0.6413**2 / 12  # about the centre of mass
    B_p: float = 0.0024  # viscous damping at the pivot (N m s/rad)
    # Plant-only deviations (zero / one in the vendor model).
    eta: float = 1.0  # gearbox x motor efficiency
    M_w: float = 0.0  # extra mass on the cart (the IP02's 0.37 kg weight)
    F_c: float = 0.0  # Coulomb friction force on the track (N)
    u_max: float = 10.0  # the DAQ's output range (V)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"robot.params.{name} must be finite and >= 0, got {value}")
        for name in ("M_c", "k_g", "r_mp", "k_t", "R_m", "M_p", "l_p", "eta", "u_max"):
            if getattr(self, name) <= 0:
                raise ValueError(f"robot.params.{name} must be > 0, got {getattr(self, name)}")

    @property
    def M_eq(self) -> float:
        """Lumped cart mass: cart, extra weight and the rotor inertia seen at the pinion (kg)."""
        return self.M_c + self.M_w + self.k_g**2 * self.J_m / self.r_mp**2


#: Plant deviations from the vendor model (:mod:`gpbal.robots.cartpole`'s docstring); ``delay_s`` (actuation delay,
#: s) is engine-side.
CARTPOLE_MISMATCH: dict[str, dict] = {
    "none": {},
    "vendor_gap": {"eta": 0.9 * 0.69, "M_w": 0.37, "B_eq": 5.4},
    "hardware": {"eta": 0.9 * 0.69, "M_w": 0.37, "B_eq": 5.4, "F_c": 0.5, "delay_s": 0.02},
}


#: the cartpole robot's torch-free facts (its robot class takes name, m, n and spec from here)
CARTPOLE = RobotDefinition(name="cartpole", m=1, n=1, params=CartPoleParams, mismatch=CARTPOLE_MISMATCH,
                           spec=StateSpec(("x_c",), ("x_c_dot",), ("alpha",), ("alpha_dot",), ("V_m",), ()))
