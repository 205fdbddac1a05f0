"""Desired external trajectories theta_1d(t) with the derivatives the controllers need.

Every trajectory maps times ``t`` of shape ``B x K`` (``B`` runs, ``K`` instants each) to position, velocity and
acceleration of shape ``B x K x m``. Parameters are floats, or ``B``-tensors when each run follows its own
member of the family (the bikebot's seven data-collection sinusoids). Each configurable trajectory's parameters,
their checks and its ``m`` are a torch-free dataclass of :mod:`gpbal.trajectory_params` it derives from.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import torch
from torch import Tensor

from gpbal.trajectory_params import (
    CircleParams,
    CompositeSineParams,
    SinusoidParams,
    SquareWaveParams,
    StraightLineParams,
    TrajectoryShape,
)


@dataclass
class Reference:
    """``pos``, ``vel``, ``acc``: each ``B x K x m``."""

    pos: Tensor
    vel: Tensor
    acc: Tensor


def _param(value: float | Tensor, t: Tensor) -> float | Tensor:
    """Broadcast a per-run parameter (``B``) against times ``B x K``."""
    if isinstance(value, Tensor):
        return value.to(t).reshape(-1, *([1] * (t.dim() - 1)))
    return value


class Trajectory(TrajectoryShape, abc.ABC):
    """A desired trajectory for the ``m`` actuated coordinates (:meth:`check_robot` compares them with a robot's)."""

    @abc.abstractmethod
    def __call__(self, t: Tensor) -> Reference:
        """Evaluate at times ``t`` (``B x K``); returns ``B x K x m`` position/velocity/acceleration."""


class CompositeSine(CompositeSineParams, Trajectory):
    """``theta_1d = a1 sin(w1 t) + a2 sin(w2 t)`` (paper Section VI-B: 0.6 sin t + 0.4 sin 4t)."""

    def __call__(self, t: Tensor) -> Reference:
        a1, w1, a2, w2 = self.a1, self.w1, self.a2, self.w2
        pos = a1 * torch.sin(w1 * t) + a2 * torch.sin(w2 * t)
        vel = a1 * w1 * torch.cos(w1 * t) + a2 * w2 * torch.cos(w2 * t)
        acc = -a1 * w1**2 * torch.sin(w1 * t) - a2 * w2**2 * torch.sin(w2 * t)
        return Reference(pos[..., None], vel[..., None], acc[..., None])


class SquareWave(SquareWaveParams, Trajectory):
    """``theta_1d = A sgn(sin(w t))`` with ``sgn(0) = 1`` (paper Section VI-B); derivatives zero."""

    def __call__(self, t: Tensor) -> Reference:
        pos = torch.where(torch.sin(self.omega * t) >= 0, self.amplitude, -self.amplitude).to(t)
        zero = torch.zeros_like(pos)
        return Reference(pos[..., None], zero[..., None], zero[..., None])


class _Planar(Trajectory):
    """Planar path ``(X_d(t), Y_d(t))`` for the bikebot (m = 2)."""

    m = 2

    @abc.abstractmethod
    def xy(self, t: Tensor) -> tuple[tuple[Tensor, Tensor, Tensor], tuple[Tensor, Tensor, Tensor]]:
        """``((X, X_dot, X_ddot), (Y, Y_dot, Y_ddot))``, each ``B x K``."""

    def __call__(self, t: Tensor) -> Reference:
        (x, xd, xdd), (y, yd, ydd) = self.xy(t)
        return Reference(torch.stack([x, y], -1), torch.stack([xd, yd], -1), torch.stack([xdd, ydd], -1))


class StraightLine(StraightLineParams, _Planar):
    """``X_d = v t``, ``Y_d = offset``."""

    def xy(self, t):
        zero = torch.zeros_like(t)
        v = _param(self.speed, t)
        return (v * t, v + zero, zero), (_param(self.offset, t) + zero, zero, zero)


class Sinusoid(SinusoidParams, _Planar):
    """``X_d = v t``, ``Y_d = A sin(2 pi t / T)`` (paper: v = 2 m/s, T = 3.5 s, A in 0.2..0.5 m).

    Optionally the forward speed is modulated, ``X_d_dot = v + a_v sin(2 pi t / T_v)`` (``speed_amplitude``
    ``a_v``, ``speed_period`` ``T_v``; default off), which data collection uses to excite the tangential
    acceleration. ``amplitude``, ``period``, ``speed_amplitude`` and ``speed_period`` may be per-run tensors (``B``).
    """

    def xy(self, t):
        v, a, av = _param(self.speed, t), _param(self.amplitude, t), _param(self.speed_amplitude, t)
        w, wv = 2 * math.pi / _param(self.period, t), 2 * math.pi / _param(self.speed_period, t)
        zero = torch.zeros_like(t)
        y = a * torch.sin(w * t)
        x = v * t + (av / wv) * (1 - torch.cos(wv * t))
        return (x, v + av * torch.sin(wv * t) + zero, av * wv * torch.cos(wv * t) + zero), \
            (y, a * w * torch.cos(w * t), -(w**2) * y)


class Circle(CircleParams, _Planar):
    """Counter-clockwise circle of radius ``R`` at speed ``v`` starting at the origin heading along +X."""

    def xy(self, t):
        r, w = self.radius, self.speed / self.radius
        s, c = torch.sin(w * t), torch.cos(w * t)
        return (r * s, r * w * c, -r * w**2 * s), (r * (1 - c), r * w * s, r * w**2 * c)


class Stationary(Trajectory):
    """``theta_1d = 0`` in ``m`` dimensions: the placeholder reference of open-loop data collection."""

    def __init__(self, m: int) -> None:
        self.m = m

    def __call__(self, t: Tensor) -> Reference:
        zero = torch.zeros(*t.shape, self.m, dtype=t.dtype)
        return Reference(zero, zero, zero)
