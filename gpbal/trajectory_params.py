"""The trajectories' parameters, their checks and dimensions ``m``, without torch.

Each configurable trajectory of :mod:`gpbal.trajectories` is its parameter dataclass here plus the evaluation
there (``class Circle(CircleParams, Trajectory)``), so the config checks (:mod:`gpbal.pipeline.precheck`) build
the parameters and compare ``m`` with the robot's before torch is imported. A parameter may be a float or, where
a trajectory says so, a ``B``-tensor (one value per run); the checks here handle both without importing torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


def _all_positive(value: Any) -> bool:
    """``value > 0`` for a number, every entry of a list or a tensor."""
    if isinstance(value, (int, float)):
        return value > 0
    if isinstance(value, Sequence) and not isinstance(value, str):  # a list, or a config's ListConfig
        return all(_all_positive(v) for v in value)
    return bool((value > 0).all())


class TrajectoryShape:
    """A trajectory's dimension: it drives the ``m`` actuated coordinates of a robot."""

    m: int

    def check_robot(self, robot_name: str, m: int) -> None:
        """Raise if this trajectory cannot drive the robot (wrong dimension)."""
        if m != self.m:
            raise ValueError(
                f"trajectory {type(self).__name__.removesuffix('Params')} has m={self.m} but robot {robot_name!r} "
                f"has m={m}; pick a trajectory for {robot_name}"
            )


@dataclass(eq=False)
class CompositeSineParams(TrajectoryShape):
    """``theta_1d = a1 sin(w1 t) + a2 sin(w2 t)`` (paper Section VI-B: 0.6 sin t + 0.4 sin 4t)."""

    m = 1
    a1: float = 0.6
    w1: float = 1.0
    a2: float = 0.4
    w2: float = 4.0


@dataclass(eq=False)
class SquareWaveParams(TrajectoryShape):
    """``theta_1d = A sgn(sin(w t))`` with ``sgn(0) = 1`` (paper Section VI-B)."""

    m = 1
    amplitude: float = 0.6
    omega: float = 1.0


@dataclass(eq=False)
class StraightLineParams(TrajectoryShape):
    """``X_d = v t``, ``Y_d = offset`` (bikebot, m = 2)."""

    m = 2
    speed: float = 2.0
    offset: float = 0.0


@dataclass(eq=False)
class SinusoidParams(TrajectoryShape):
    """``X_d = v t``, ``Y_d = A sin(2 pi t / T)``, optionally a speed modulation ``a_v sin(2 pi t / T_v)`` (bikebot,
    m = 2); ``amplitude``, ``period``, ``speed_amplitude`` and ``speed_period`` may be per-run tensors (``B``)."""

    m = 2
    speed: float = 2.0
    amplitude: float | Any = 0.4
    period: float | Any = 3.5
    speed_amplitude: float | Any = 0.0
    speed_period: float | Any = 5.0

    def __post_init__(self) -> None:
        if not _all_positive(self.period) or not _all_positive(self.speed_period):
            raise ValueError(f"trajectory.period and speed_period must be > 0, got {self.period}, {self.speed_period}")


@dataclass(eq=False)
class CircleParams(TrajectoryShape):
    """Counter-clockwise circle of radius ``R`` at speed ``v`` (bikebot, m = 2)."""

    m = 2
    radius: float = 3.8
    speed: float = 2.0

    def __post_init__(self) -> None:
        if self.radius <= 0:
            raise ValueError(f"trajectory.radius must be > 0, got {self.radius}")
