"""The rig effects a robot carries (:class:`RigEffects`), a plain dataclass without torch so that the config checks
validate a mismatch preset's and ``robot.plant``'s rig keys before the heavy imports (:mod:`gpbal.sim.rig` applies
them)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["RIG_FIELDS", "RigEffects", "check_actuator", "split_rig"]


@dataclass(frozen=True)
class RigEffects:
    """Engine-side rig effects (all off by default). Units: those of the input (``u_d``, ``u_f``) or rad.

    Attributes:
        deadzone: deadzone half-width on ``u_d`` (V on the Furuta, rad of steer on the bikebot).
        lag_s: first-order actuator time constant on ``u_d`` (s); 0: none.
        ud_dist_std: stationary std of the disturbance on ``u_d`` (input units).
        uf_dist_std: stationary std of the disturbance on each ``u_f`` (input units; m/s^2 on the bikebot).
        alpha_dist_std: stationary std of the disturbance acceleration on ``alpha2_dot`` (rad/s^2).
        dist_tau: correlation time of the three disturbances (s).
        alpha_bias_std: std of the per-run constant bias of the measured ``alpha1`` (rad).
        alpha_noise_std: std of the white noise on the measured ``alpha1`` (rad).
        stiction: breakaway level of the actuated joint at rest, beyond the holding input (input units: V on the
            Furuta); 0: none.
        backlash: total play of the actuator's gears (rad at the load: the Furuta's arm, the bikebot's fork).
        seed: seed of the disturbance / bias generator.
    """

    deadzone: float = 0.0
    lag_s: float = 0.0
    ud_dist_std: float = 0.0
    uf_dist_std: float = 0.0
    alpha_dist_std: float = 0.0
    dist_tau: float = 0.2
    alpha_bias_std: float = 0.0
    alpha_noise_std: float = 0.0
    stiction: float = 0.0
    backlash: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"robot.plant.{f.name} (rig effect) must be a finite number >= 0, got {value!r}")
        if self.dist_tau <= 0:
            raise ValueError(f"robot.plant.dist_tau must be > 0 (s), got {self.dist_tau}")
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def actuates(self) -> bool:
        """Whether any input-side or plant-side effect is on."""
        return any((self.deadzone, self.lag_s, self.ud_dist_std, self.uf_dist_std, self.alpha_dist_std,
                    self.stiction, self.backlash))

    @property
    def measures(self) -> bool:
        """Whether any measurement effect is on."""
        return bool(self.alpha_bias_std or self.alpha_noise_std)


def check_actuator(rig: RigEffects, m: int, position_input: bool, motor_damping: bool) -> None:
    """``ValueError`` unless a robot's actuator can carry ``rig``'s stiction and backlash (the checks
    :class:`~gpbal.sim.rig.RigActuator` makes, here before torch loads: the config checks call it).

    Args:
        rig: the effects. m: the robot's number of inputs. position_input: ``u_d`` commands a position
            (``Robot.position_input``: backlash is then a play on the command, stiction not modelled).
        motor_damping: the plant has a motor speed-torque slope (``plant.motor_damping``), which a torque-driven
            joint's backlash needs to cross its gap.
    """
    if rig.stiction > 0 and (m != 1 or position_input):
        raise ValueError(f"robot.plant.stiction={rig.stiction} needs a torque-driven one-input robot (the Furuta); "
                         "a position-commanded actuator's stiction is a dead band: use robot.plant.backlash")
    if rig.backlash > 0 and not position_input:
        if m != 1:
            raise ValueError(f"robot.plant.backlash={rig.backlash}: a torque-driven joint's backlash needs a "
                             f"one-input robot, this one has {m} inputs")
        if not motor_damping:
            raise ValueError(f"robot.plant.backlash={rig.backlash}: the plant has no motor_damping (the motor's "
                             "speed-torque slope the gap crossing needs; the Furuta's SRV02 has one)")


#: names a mismatch preset or ``robot.plant`` may set on the rig
RIG_FIELDS: frozenset[str] = frozenset(f.name for f in dataclasses.fields(RigEffects))


def split_rig(values: dict) -> tuple[dict, dict]:
    """``values`` -> (its rig-effect keys, the rest)."""
    rig = {k: v for k, v in values.items() if k in RIG_FIELDS}
    return rig, {k: v for k, v in values.items() if k not in RIG_FIELDS}
