"""Controller interface shared by the EIC baseline and the GP learning controllers."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

from torch import Tensor

from gpbal.robots.base import Robot
from gpbal.trajectories import Trajectory


@dataclass
class ControlOutput:
    """One control step for ``B`` runs.

    Attributes:
        u: ``B x m`` input ``[u_d, u_f]`` (before actuator saturation).
        alpha_d: ``B x 2n`` the controller's own balance profile ``[alpha_1d, alpha_2d]`` at this instant.
        info: per-run diagnostics (each ``B`` or ``B x ...``), recorded by the engine.
    """

    u: Tensor
    alpha_d: Tensor
    info: dict[str, Tensor] = field(default_factory=dict)


class Controller(abc.ABC):
    """A batched feedback controller. ``reset`` once per batch, then ``step`` every control period."""

    @abc.abstractmethod
    def reset(self, robot: Robot, trajectory: Trajectory, y0: Tensor, dt: float) -> None:
        """Prepare for a batch starting from measurement ``y0`` (``B x (2m+2n)``) with control period ``dt``."""

    @abc.abstractmethod
    def step(self, t: float, y: Tensor) -> ControlOutput:
        """Control at time ``t`` from measurement ``y`` (``B x (2m+2n)``)."""
