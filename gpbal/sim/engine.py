"""Closed-loop engine: controller every ``dt`` with zero-order hold, plant by RK4 sub-steps.

The robot's rig effects (``robot.rig``, :mod:`gpbal.sim.rig`: deadzone, actuator lag, backlash, stiction,
disturbances, measurement bias and noise) wrap the input, the plant and the sensor; with the default (all off) rig
nothing changes.

``B`` runs advance in one tensor. A run whose robot falls is *frozen*: its state is held at the instant of
the fall, it receives no further input, and it is reported in ``failed`` (and kept out of the RMSEs by
:mod:`gpbal.metrics`), never dropped.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from gpbal.control.base import Controller
from gpbal.robots.base import Robot
from gpbal.sim.integrators import rk4_step
from gpbal.sim.rig import RigActuator, RigEffects, RigSensor
from gpbal.sim.sensors import Sensor
from gpbal.trajectories import Trajectory

log = logging.getLogger(__name__)


@dataclass
class Rollout:
    """Recorded closed-loop batch (numpy, float64).

    Attributes:
        t: ``T`` sample times (s), ``t_k = k dt``.
        state: ``B x T x (2m+2n)`` true state in paper coordinates.
        measured: ``B x T x (2m+2n)`` what the controller saw.
        reference: ``B x T x 2m`` ``[theta_1d, theta_2d]``.
        reference_acc: ``B x T x m`` ``theta_1d`` second derivative.
        alpha_d: ``B x T x 2n`` the controller's balance profile.
        u: ``B x T x m`` applied (saturated, delayed) input.
        failed: ``B`` bool.
        fail_time: ``B`` time of the fall (s), NaN if none.
        info: controller diagnostics, each ``B x T x ...``.
    """

    t: np.ndarray
    state: np.ndarray
    measured: np.ndarray
    reference: np.ndarray
    reference_acc: np.ndarray
    alpha_d: np.ndarray
    u: np.ndarray
    failed: np.ndarray
    fail_time: np.ndarray
    info: dict[str, np.ndarray] = field(default_factory=dict)

    def valid_mask(self) -> np.ndarray:
        """``B x T`` True where the run had not fallen yet."""
        fall = np.where(np.isnan(self.fail_time), np.inf, self.fail_time)
        return self.t[None, :] < fall[:, None]

    def to_npz_dict(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k) for k in
               ("t", "state", "measured", "reference", "reference_acc", "alpha_d", "u", "failed", "fail_time")}
        out.update({f"info_{k}": v for k, v in self.info.items()})
        return out


def substeps_for(dt: float, plant_dt: float) -> int:
    """Number of plant steps per control period; ``dt`` must be a multiple of ``plant_dt``."""
    ratio = dt / plant_dt
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"sim.dt={dt} is not a whole multiple of sim.plant_dt={plant_dt}")
    return k


def simulate(
    robot: Robot,
    controller: Controller,
    trajectory: Trajectory,
    s0: Tensor,
    duration: float,
    dt: float = 0.02,
    plant_dt: float = 0.001,
    sensor: Sensor | None = None,
    fall_angle: float | None = None,
    progress: bool = True,
    desc: str = "closed loop",
) -> Rollout:
    """Run ``B`` closed loops in one batch.

    Args:
        robot: the robot (its ``plant`` is integrated).
        controller: batched controller, reset here.
        trajectory: desired ``theta_1d``.
        s0: ``B x S`` initial internal plant states.
        duration: seconds to simulate.
        dt: control period (zero-order hold).
        plant_dt: RK4 step; ``dt`` must be a multiple of it.
        sensor: measurement model (default ideal).
        fall_angle: override of ``robot.fall_angle`` (data collection uses pi/3).
        progress: show a progress bar over control steps.

    Returns:
        The recorded :class:`Rollout` with ``T = round(duration / dt)`` samples.
    """
    if duration <= 0:
        raise ValueError(f"duration must be > 0, got {duration}")
    trajectory.check_robot(robot.name, robot.m)
    n_sub = substeps_for(dt, plant_dt)
    h = dt / n_sub
    n_steps = int(round(duration / dt))
    B = s0.shape[0]
    sensor = sensor or Sensor(robot.m, robot.n)
    rig: RigEffects = getattr(robot, "rig", None) or RigEffects()
    if rig.measures:
        sensor = RigSensor(sensor, rig, robot.m, robot.n)
    act = (RigActuator(rig, B, robot.m, robot.n, robot.alpha_rate_index, s0.dtype, plant=robot.plant,
                       position_input=robot.position_input) if rig.actuates else None)
    dynamics = act.dynamics(robot.plant.dynamics) if act is not None else robot.plant.dynamics
    s = s0.clone()
    x = robot.to_x(s)
    sensor.reset(x)
    y = sensor(x)
    controller.reset(robot, trajectory, y, dt)
    delay_steps = int(round(robot.delay_s / dt))
    if abs(delay_steps * dt - robot.delay_s) > 1e-9:
        raise ValueError(f"actuation delay {robot.delay_s} s is not a whole number of control periods dt={dt}")
    delay = [torch.zeros(B, robot.m, dtype=s.dtype) for _ in range(delay_steps)]

    frozen = robot.failed(x, fall_angle)
    fail_time = torch.where(frozen, 0.0, math.nan).to(s.dtype)
    rec: dict[str, list[Tensor]] = {k: [] for k in ("state", "measured", "ref", "ref_acc", "alpha_d", "u")}
    info: dict[str, list[Tensor]] = {}
    times = torch.arange(n_steps, dtype=s.dtype) * dt
    t_start = time.perf_counter()
    for k in tqdm(range(n_steps), desc=desc, disable=not progress, leave=False, mininterval=1.0):
        if not progress and k and k % max(1, n_steps // 10) == 0:  # sweeps log instead of drawing a bar
            spent = time.perf_counter() - t_start
            log.info("%s: step %d/%d, %.0f s elapsed, ~%.0f s left", desc or "simulate", k, n_steps, spent,
                     spent * (n_steps - k) / k)
        t = float(times[k])
        if k > 0:
            y = sensor(x)
        out = controller.step(t, y)
        u = robot.clip_input(out.u)
        if act is not None:
            u = act.command(u)
        if delay:
            delay.append(u)
            u = delay.pop(0)
        u = torch.where(frozen[:, None], torch.zeros_like(u), u)
        ref = trajectory(torch.full((B, 1), t, dtype=s.dtype))
        rec["state"].append(x)
        rec["measured"].append(y)
        rec["ref"].append(torch.cat([ref.pos[:, 0], ref.vel[:, 0]], dim=1))
        rec["ref_acc"].append(ref.acc[:, 0])
        rec["alpha_d"].append(out.alpha_d.detach())
        rec["u"].append(u)
        for name, val in out.info.items():
            info.setdefault(name, []).append(val.detach())

        s_next = s
        for _ in range(n_sub):
            if act is None:
                s_next = rk4_step(dynamics, s_next, u, h)
            else:
                u_h = act.substep(u, h, s_next)
                s_next = act.project(s_next, rk4_step(dynamics, s_next, u_h, h), u_h)
            if sensor.tracks_substeps:  # a sensor sampling faster than the control loop
                sensor.track(torch.where(frozen[:, None], x, robot.to_x(s_next)), h)
        s = torch.where(frozen[:, None], s, s_next)
        x = robot.to_x(s)
        new_fail = robot.failed(x, fall_angle) & ~frozen
        fail_time = torch.where(new_fail, t + dt, fail_time)
        frozen = frozen | new_fail
        if act is not None:
            act.advance(dt)

    def stack(seq: list[Tensor]) -> np.ndarray:
        return torch.stack(seq, dim=1).cpu().numpy()

    return Rollout(
        t=times.numpy(),
        state=stack(rec["state"]),
        measured=stack(rec["measured"]),
        reference=stack(rec["ref"]),
        reference_acc=stack(rec["ref_acc"]),
        alpha_d=stack(rec["alpha_d"]),
        u=stack(rec["u"]),
        failed=frozen.cpu().numpy(),
        fail_time=fail_time.cpu().numpy(),
        info={k: stack(v) for k, v in info.items()},
    )
