"""What a robot is before any tensor exists: its dimensions, column names, parameter class, mismatch presets and GP
frames, and the parameter arithmetic of a plant (presets, gap scaling, plant-only overrides).

Plain Python without torch: the config checks (:mod:`gpbal.pipeline.precheck`) validate ``robot.*`` with the same
functions the robot classes call, before the heavy imports. Each robot keeps its parameters and presets in a
module of its own (``gpbal/robots/<name>_params.py``) holding a :class:`RobotDefinition`; its robot class takes
``name``, ``m``, ``n`` and ``spec`` from there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from gpbal.sim.rig_effects import RIG_FIELDS, RigEffects, check_actuator, split_rig


@dataclass(frozen=True)
class StateSpec:
    """Names of the paper-coordinate columns; used for datasets, plots and GP input selection."""

    theta1: tuple[str, ...]
    theta2: tuple[str, ...]
    alpha1: tuple[str, ...]
    alpha2: tuple[str, ...]
    u_d: tuple[str, ...]
    u_f: tuple[str, ...]

    @property
    def x_names(self) -> list[str]:
        return [*self.theta1, *self.theta2, *self.alpha1, *self.alpha2]

    @property
    def z_names(self) -> list[str]:
        """The columns of a dataset's GP inputs ``z``: ``x``, then ``alpha2_dot`` (``<alpha1>_ddot``), then ``u_f``."""
        return [*self.x_names, *(f"{a}_ddot" for a in self.alpha1), *self.u_f]


@dataclass(frozen=True)
class RobotDefinition:
    """A robot's torch-free facts.

    Attributes:
        name: registry name.
        m, n: actuated and unactuated degrees of freedom.
        spec: the names of its paper-coordinate columns and inputs.
        params: the frozen parameter dataclass (its ``__post_init__`` checks the values).
        mismatch: the plant presets, ``name -> {parameter or rig or delay_s: value}``.
        frames: the GP input frames :meth:`Robot.input_frame <gpbal.robots.base.Robot.input_frame>` accepts.
        position_input: ``u_d`` commands a position (``Robot.position_input``: the bikebot's steering servo).
        motor_damping: its plant has a motor speed-torque slope (``plant.motor_damping``: a torque-driven joint's
            backlash needs it).
    """

    name: str
    m: int
    n: int
    spec: StateSpec
    params: type
    mismatch: dict[str, dict]
    frames: tuple[str, ...] = ("none",)
    position_input: bool = False
    motor_damping: bool = False

    @property
    def x_dim(self) -> int:
        return 2 * self.m + 2 * self.n

    def parameters(self, mismatch: str = "none", params: dict | None = None, gap: float | None = None,
                   plant: dict | None = None) -> tuple[Any, Any, float, RigEffects]:
        """``(nominal, plant, delay_s, rig)`` of the robot :func:`gpbal.robots.make_robot` builds from the same
        arguments; ``ValueError`` naming the first bad value (the rig's stiction and backlash included: what the
        engine's :class:`~gpbal.sim.rig.RigActuator` would refuse)."""
        nominal, full, delay_s, rig = robot_parameters(self.params, params, mismatch, self.mismatch, self.name)
        if gap is not None or plant:
            full, delay_s, rig, _ = scaled_plant(nominal, full, delay_s, rig, 1.0 if gap is None else gap, plant,
                                                 self.name)
        check_actuator(rig, self.m, self.position_input, self.motor_damping)
        return nominal, full, delay_s, rig

    def check_frame(self, frame: str) -> None:
        """``ValueError`` unless the GPs can be learned in ``frame`` on this robot."""
        if frame not in self.frames:
            raise ValueError(frame_error(frame, self.name, self.frames))

    def check_gp_inputs(self, inputs: Sequence[str], key: str = "robot.gp_inputs") -> None:
        """``ValueError`` unless every name in ``inputs`` (the value of ``key``) is a column of this robot's GP
        inputs (``spec.z_names``) and there is at least one."""
        check_gp_inputs(inputs, self.spec.z_names, key)

    def check_x0_std(self, x0_std: Sequence[float]) -> None:
        """``ValueError`` unless ``x0_std`` has one entry per paper coordinate (``2m+2n``)."""
        check_x0_std(len(x0_std), self.name, self.x_dim)


def check_gp_inputs(inputs: Sequence[str], columns: Sequence[str], key: str = "robot.gp_inputs") -> None:
    """``ValueError`` naming ``key`` and every entry of ``inputs`` that is not one of ``columns`` (and the
    columns), or saying that ``inputs`` is empty."""
    if len(inputs) == 0:
        raise ValueError(f"{key}=[] leaves the GP without inputs; name some of {list(columns)}, or null")
    missing = [c for c in inputs if c not in columns]
    if missing:
        raise ValueError(f"{key} names unknown column(s) {missing}; the data has {list(columns)}")


def frame_error(frame: str, robot: str, frames: Sequence[str] = ("none",)) -> str:
    """The message of a GP frame robot ``robot`` does not have (it has ``frames``)."""
    choices = " or ".join(repr(f) for f in frames)
    return f"gp.frame={frame!r} is not available for robot {robot!r}; use {choices}"


def check_x0_std(entries: int, robot: str, x_dim: int) -> None:
    """``ValueError`` unless an initial-state spread of ``entries`` values fits robot ``robot`` (``x_dim``)."""
    if entries != x_dim:
        raise ValueError(f"robot.x0_std has {entries} entries; {robot} needs 2m+2n = {x_dim}")


def robot_parameters(params_cls, overrides: dict | None, mismatch: str, presets: dict[str, dict], robot: str):
    """Nominal parameters with ``overrides`` and the plant's deviation preset ``mismatch``.

    Returns ``(nominal, plant_params, delay_s, rig)``: the preset's engine-side keys (``delay_s`` and the
    :class:`~gpbal.sim.rig_effects.RigEffects` fields) are split off the plant's parameters. Unknown override keys
    or presets raise ``ValueError`` naming them.
    """
    if mismatch not in presets:
        raise ValueError(f"robot.mismatch={mismatch!r} unknown for {robot}; choose from {sorted(presets)}")
    try:
        nominal = params_cls(**(overrides or {}))
    except TypeError as err:
        known = sorted(f.name for f in dataclasses.fields(params_cls))
        raise ValueError(f"robot.params has an unknown key for {robot} ({err}); known keys: {known}") from err
    gap = dict(presets[mismatch])
    delay_s = float(gap.pop("delay_s", 0.0))
    rig, gap = split_rig(gap)
    return nominal, dataclasses.replace(nominal, **gap), delay_s, RigEffects(**rig)


def scaled_plant(nominal, full, delay_s: float, rig: RigEffects, gap: float = 1.0, plant: dict | None = None,
                 robot: str = "robot") -> tuple[Any, float, RigEffects, str]:
    """The plant ``nominal + gap * (full - nominal)`` for every parameter the preset changes, then the plant-only
    overrides ``plant`` (parameter names, ``delay_s`` and the :class:`RigEffects` fields).

    Returns ``(plant parameters, delay_s, rig, label)``, the label ``" g=<gap>"`` plus the overrides, which
    :meth:`Robot.scale_gap <gpbal.robots.base.Robot.scale_gap>` appends to the mismatch name.
    """
    if not (math.isfinite(gap) and gap >= 0):
        raise ValueError(f"robot.gap must be a finite number >= 0, got {gap}")
    overrides = dict(plant or {})
    scaled = {f.name: getattr(nominal, f.name) + gap * (getattr(full, f.name) - getattr(nominal, f.name))
              for f in dataclasses.fields(full) if getattr(full, f.name) != getattr(nominal, f.name)}
    delay_s = float(overrides.pop("delay_s", delay_s))
    if delay_s < 0:
        raise ValueError(f"robot.plant.delay_s must be >= 0, got {delay_s}")
    known = {f.name for f in dataclasses.fields(full)}
    unknown = sorted(set(overrides) - known - RIG_FIELDS)
    if unknown:
        raise ValueError(f"robot.plant has unknown key(s) {unknown} for {robot}; known: "
                         f"{sorted(known | RIG_FIELDS | {'delay_s'})}")
    rig_overrides, params = split_rig(overrides)
    rig = dataclasses.replace(rig, **rig_overrides)
    params = dataclasses.replace(full, **{**scaled, **params})
    extra = "".join(f",{k}={v:g}" for k, v in sorted(overrides.items()))
    delay = f",delay_s={delay_s:g}" if "delay_s" in (plant or {}) else ""
    return params, delay_s, rig, f" g={gap:g}{extra}{delay}"
