"""Open-loop excitation for data collection (paper (51)): a multi-sine on each input, cut to zero once the
pendulum leaves the gate ``|alpha1| <= gate``. It cannot balance the robot: every swing ends in a fall.

:class:`DitheredController` adds the same kind of multi-sine to a balancing controller's command instead."""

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


class DitheredController(Controller):
    """A feedback controller with a multi-sine added to its command: closed-loop excitation.

    ``u_b = u_base,b + s_b * excitation_b(t)``: the base controller keeps the robot balanced while the dither
    drives inputs it would otherwise hold near zero (the bikebot EIC's drive ``u_f`` stays within +-0.8 m/s^2 on
    the paper's sinusoids, while a circle's catch-up asks for 2.4). The balance profile is the base's.

    Args:
        base: the balancing controller (the EIC in data collection).
        excitation: the multi-sine; build it with ``gate=math.inf`` unless the dither should stop beyond a lean.
        scale: ``B`` per-run dither scale ``s_b`` (0 leaves a run undithered).
    """

    def __init__(self, base: Controller, excitation: MultiSineExcitation, scale: Tensor) -> None:
        self.base, self.excitation, self.scale = base, excitation, scale

    def reset(self, robot: Robot, trajectory: Trajectory, y0: Tensor, dt: float) -> None:
        if self.scale.shape != (y0.shape[0],):
            raise ValueError(f"dither scale has shape {tuple(self.scale.shape)}, the batch has {y0.shape[0]} runs")
        self.base.reset(robot, trajectory, y0, dt)
        self.excitation.reset(robot, trajectory, y0, dt)

    def step(self, t: float, y: Tensor) -> ControlOutput:
        out = self.base.step(t, y)
        dither = self.excitation.step(t, y).u
        return ControlOutput(u=out.u + self.scale.to(dither)[:, None] * dither, alpha_d=out.alpha_d, info=out.info)
