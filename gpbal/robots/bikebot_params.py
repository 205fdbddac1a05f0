"""The bikebot's parameters (:class:`BikebotParams`) and plant presets (:data:`BIKEBOT_MISMATCH`), without torch
(:mod:`gpbal.robots.definition`); :mod:`gpbal.robots.bikebot` holds the dynamics."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from gpbal.robots.definition import RobotDefinition, StateSpec


@dataclass(frozen=True)
class BikebotParams:
    """Physical parameters (SI). Defaults: BicycleParameters "Balanceassist v1" (DESIGN.md §3).

    Attributes:
        m_b: total mass (kg).
        h_b: height of the mass centre above the ground (m).
        l: wheelbase (m).
        caster: steer-axis tilt, the paper's casting angle vartheta (rad).
        J_b: roll moment of inertia about the body x-axis through the mass centre (kg m^2).
        steer_max: steering actuator limit ``|u_d|`` (rad).
        accel_max: drive limit ``|u_f| = |v_c_dot|`` (m/s^2).
        v_min: speed floor used where the model divides by ``v_c`` (m/s).
        steer_offset: plant-only steering zero-point error (rad); 0 in the vendor model.
    """

    m_b: float = 33.1
    h_b: float = 0.532
    l: float = 1.113
    caster: float = 0.255
    J_b: float = 2.29
    steer_max: float = 0.6
    accel_max: float = 3.0
    v_min: float = 0.1
    # Plant-only deviation (zero in the vendor model).
    steer_offset: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"robot.params.{name} must be a finite number, got {value}")
        for name in ("m_b", "h_b", "l", "accel_max", "v_min"):
            if getattr(self, name) <= 0:
                raise ValueError(f"robot.params.{name} must be > 0, got {getattr(self, name)}")
        if self.J_b < 0:
            raise ValueError(f"robot.params.J_b must be >= 0, got {self.J_b}")
        if not 0 <= self.caster < math.pi / 2:
            raise ValueError(f"robot.params.caster must be in [0, pi/2) rad, got {self.caster}")
        if not 0 < self.steer_max < math.pi / 2:
            raise ValueError(f"robot.params.steer_max must be in (0, pi/2) rad, got {self.steer_max}")
        if abs(self.steer_offset) >= self.steer_max:
            raise ValueError(
                f"robot.params.steer_offset must be smaller in magnitude than steer_max={self.steer_max}, "
                f"got {self.steer_offset}"
            )

    @property
    def J_t(self) -> float:
        """Roll inertia about the ground contact line, ``m_b h_b^2 + J_b`` (kg m^2)."""
        return self.m_b * self.h_b**2 + self.J_b


#: Plant deviations from the vendor model. ``delay_s`` is engine-side (actuation lag in seconds).
BIKEBOT_MISMATCH: dict[str, dict] = {
    "none": {},
    # The computer, batteries and actuators a robotised bike carries sit high on the frame: the mass centre
    # rises 15 %, which lengthens the effective pendulum and weakens roll authority per steering angle.
    "com_height": {"h_b": 0.532 * 1.15},
    # The "vendor gap" of a bike rebuilt as a robot: +10 % mass and +15 % COM height from the added hardware,
    # +20 % roll inertia (payload far from the roll axis), a 0.01 rad (0.6 deg) steering zero-point error from
    # encoder mounting, and one control period (20 ms) of steering/drive latency (servo bus + amplifier).
    "vendor_gap": {
        "m_b": 33.1 * 1.10,
        "h_b": 0.532 * 1.15,
        "J_b": 2.29 * 1.20,
        "steer_offset": 0.01,
        "delay_s": 0.02,
    },
    # The twin of the paper's bikebot: only effects a robotised bicycle has, each inside BIKEBOT_TWIN_RANGES,
    # magnitudes calibrated to the paper's Table II EIC row (gpbal-calibrate; docs/results/twin_calibration.md,
    # docs/results/twin_round3.md, docs/results/twin_round4.md). Best trial of the fourth round: trial 23 of
    # calibration=bikebot_refine (24 trials, objective 2.95, against the third study's 21.9; rounded to 3
    # significant digits), started at the third study's twin with the IMU roll bias raised to 0.02 rad; no fall in
    # 288 EIC runs (96 per path) on seeds other than the evaluation's.
    "paper_rig": {"h_b": 0.614, "steer_offset": 1.81e-4, "lag_s": 1.21e-2, "ud_dist_std": 8.49e-4,
                  "uf_dist_std": 0.161, "alpha_dist_std": 0.0383, "dist_tau": 0.5, "alpha_bias_std": 2.36e-2,
                  "alpha_noise_std": 1.01e-4, "backlash": 5.62e-3},
}


#: the bikebot robot's torch-free facts (its robot class takes name, m, n and spec from here)
BIKEBOT = RobotDefinition(name="bikebot", m=2, n=1, params=BikebotParams, mismatch=BIKEBOT_MISMATCH,
                          spec=StateSpec(("X", "Y"), ("X_dot", "Y_dot"), ("phi",), ("phi_dot",), ("steer",),
                                         ("v_dot",)),
                          frames=("none", "heading"), position_input=True)
