"""Open-loop excitation for data collection (paper (51)): a multi-sine on each input, cut to zero once the
pendulum leaves the gate ``|alpha1| <= gate``. It cannot balance the robot: every swing ends in a fall."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.control.base import Controller, ControlOutput
from gpbal.robots.base import Robot
from gpbal.trajectories import Trajectory


class MultiSineExcitation(Controller):
    """``u_i(t) = sum_k a_ik sin(w_ik (t + t0_b))`` while ``|alpha1| <= gate``, else 0.

    Args:
        amplitudes: ``m`` lists of amplitudes (paper: ``[[3.0, 1.5]]`` V).
        frequencies: ``m`` lists of angular frequencies (paper: ``[[8.0, 40.0]]`` rad/s).
        gate: the excitation is switched off beyond this ``|alpha1|`` (paper: pi/3).
        phase: ``B`` time offsets ``t0_b`` (s): each swing starts at another instant of the excitation, as the
            manual swing-ups on the hardware did.
    """

    def __init__(self, amplitudes: list[list[float]], frequencies: list[list[float]], gate: float = math.pi / 3,
                 phase: Tensor | None = None) -> None:
        if len(amplitudes) != len(frequencies) or any(
            len(a) != len(w) for a, w in zip(amplitudes, frequencies, strict=True)
        ):
            raise ValueError(f"amplitudes {amplitudes} and frequencies {frequencies} must have the same shape")
        self.amplitudes, self.frequencies, self.gate = amplitudes, frequencies, gate
        self.phase = phase

    def reset(self, robot: Robot, trajectory: Trajectory | None, y0: Tensor, dt: float) -> None:
        if len(self.amplitudes) != robot.m:
            raise ValueError(
                f"excitation has {len(self.amplitudes)} input channels, robot {robot.name} has m={robot.m}"
            )
        self.robot = robot
        B = y0.shape[0]
        self._phase = torch.zeros(B, dtype=y0.dtype) if self.phase is None else self.phase.to(y0)

    def step(self, t: float, y: Tensor) -> ControlOutput:
        tt = t + self._phase
        cols = [sum(a * torch.sin(w * tt) for a, w in zip(amps, freqs, strict=True))
                for amps, freqs in zip(self.amplitudes, self.frequencies, strict=True)]
        u = torch.stack(cols, dim=1)
        _, _, al1, _ = self.robot.split(y)
        inside = (al1.abs() <= self.gate).all(dim=1, keepdim=True)
        u = torch.where(inside, u, torch.zeros_like(u))
        return ControlOutput(u=u, alpha_d=torch.zeros(y.shape[0], 2 * self.robot.n, dtype=y.dtype))
