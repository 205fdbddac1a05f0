"""The Furuta pendulum's parameters (:class:`FurutaParams`) and plant presets (:data:`FURUTA_MISMATCH`), without
torch (:mod:`gpbal.robots.definition`); :mod:`gpbal.robots.furuta` holds the dynamics."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from gpbal.robots.definition import RobotDefinition, StateSpec


@dataclass(frozen=True)
class FurutaParams:
    """Physical parameters (SI). Defaults: Quanser ``config_sp.m``, ``config_srv02.m``, ``setup_rotpen.m``."""

    m_p: float = 0.127
    l_p: float = 0.33655  # full pendulum length, COM at l_p / 2
    J_p: float = 0.127 * 0.33655**2 / 12
    l_r: float = 0.2159
    J_r: float = 9.983e-4
    d_r: float = 0.0024
    d_p: float = 0.0024
    k_g: float = 70.0
    k_t: float = 7.683e-3
    k_m: float = 7.678e-3
    R_m: float = 2.6
    # Plant-only deviations (zero / one in the vendor model).
    eta: float = 1.0  # gearbox x motor efficiency
    J_eq: float = 0.0  # extra base inertia (gearbox + load gear)
    B_eq: float = 0.0  # extra viscous damping at the base
    tau_c: float = 0.0  # Coulomb friction torque at the base
    u_max: float = 10.0  # amplifier limit (V)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"robot.params.{name} must be finite and >= 0, got {value}")
        for name in ("m_p", "l_p", "l_r", "k_g", "k_t", "R_m", "eta", "u_max"):
            if getattr(self, name) <= 0:
                raise ValueError(f"robot.params.{name} must be > 0, got {getattr(self, name)}")


#: Plant deviations from the vendor model (DESIGN.md §3). ``delay_s`` (actuation delay, s) and the
#: encoder are engine-side.
FURUTA_MISMATCH: dict[str, dict] = {
    "none": {},
    # Quanser's own efficiencies eta_g eta_m = 0.9 x 0.69, which its ABCD model for the controller omits.
    "efficiency": {"eta": 0.9 * 0.69},
    # The "vendor gap": efficiencies, the SRV02 gearbox inertia and damping the ROTPEN model leaves out.
    "vendor_gap": {"eta": 0.9 * 0.69, "J_eq": 2.08e-3, "B_eq": 0.004},
    # vendor_gap plus Coulomb friction and a one-sample actuation delay.
    "hardware": {"eta": 0.9 * 0.69, "J_eq": 2.08e-3, "B_eq": 0.004, "tau_c": 0.01, "delay_s": 0.02},
    # The twin of the paper's rig: only effects a Quanser SRV02 + ROTPEN bench has, each inside FURUTA_TWIN_RANGES,
    # magnitudes calibrated to the paper's Table I EIC row (gpbal-calibrate; docs/results/twin_calibration.md). Use
    # it with sim=paper_rig_furuta (4096-count encoders, velocities differentiated at the 1 kHz servo rate).
    # Best of the second study (trial 5 of 6 continuing the first study's 12; objective 5.72, no fall; rounded to
    # 3 significant digits).
    "paper_rig": {"eta": 0.942, "J_eq": 3.21e-5, "B_eq": 1.84e-4, "tau_c": 1.09e-3, "u_max": 6.29,
                  "ud_dist_std": 0.0113, "alpha_dist_std": 0.0362, "dist_tau": 0.2, "alpha_bias_std": 1.20e-3,
                  "stiction": 0.0789, "backlash": 6.06e-4},
}


#: the furuta robot's torch-free facts (its robot class takes name, m, n and spec from here)
FURUTA = RobotDefinition(name="furuta", m=1, n=1, params=FurutaParams, mismatch=FURUTA_MISMATCH,
                         spec=StateSpec(("theta",), ("theta_dot",), ("alpha",), ("alpha_dot",), ("V_m",), ()),
                         motor_damping=True)
