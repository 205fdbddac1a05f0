"""Data collection (paper Section VI-B, DESIGN.md §4): swings or trials are simulated as one batch, the
measured positions are differentiated numerically and turned into GP samples
``x = (theta, alpha, alpha2_dot, u_f)``, ``y_alpha = u_d - alpha2_dot``, ``y_theta = theta2_dot``.

Two collectors, both robot-agnostic:

- :class:`OpenLoopCollector`: many swings started near upright with a random push under the multi-sine
  excitation (51); a swing ends when ``|alpha1| > gate`` (pi/3), standing in for the manual swing-up of the
  hardware. No stabilising controller is involved ("free of stable motion in training data").
- :class:`TrackingTrialsCollector`: the EIC baseline tracks a family of sinusoids (the paper's bikebot protocol,
  seven trials of about 7 s, A_y from 0.2 to 0.5 m).
"""

from __future__ import annotations

import logging
import math

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from gpbal.control.eic import EICController
from gpbal.control.open_loop import DitheredController, MultiSineExcitation
from gpbal.data.closed_loop_settings import PAIRS
from gpbal.data.collector_settings import OpenLoopSettings, TrackingTrialsSettings
from gpbal.data.dataset import Dataset
from gpbal.data.derivatives import differentiate_midpoints, filtered_midpoints, filtered_zoh
from gpbal.robots.base import Robot
from gpbal.sim.engine import Rollout, simulate
from gpbal.sim.sensors import EncoderSensor, Sensor
from gpbal.trajectories import Sinusoid, Stationary

log = logging.getLogger(__name__)


def rollout_to_dataset(robot: Robot, ro: Rollout, half_width: int = 3, meta: dict | None = None,
                       pairs: str = "value") -> Dataset:
    """GP samples from the *measured* positions of a rollout, at the midpoints between log samples.

    Only midpoints whose whole stencil lies before the run's fall are kept.

    Args:
        robot: the robot (dimensions and column names).
        ro: a rollout logged at the data rate (``ro.t`` spacing ``h``).
        half_width: stencil half width (``2w`` samples per derivative).
        pairs: ``"value"``: inputs are the stencil fit's value and slope at the midpoint, paired with ``u_k``,
            the input held there; ``"filtered"``: every signal and the held input through the acceleration
            stencil's own kernel (:func:`~gpbal.data.derivatives.filtered_midpoints`,
            :func:`~gpbal.data.derivatives.filtered_zoh`), so a linear relation between them holds exactly.

    Returns:
        Dataset with one segment per run.
    """
    if pairs not in PAIRS:
        raise ValueError(f"pairs must be one of {list(PAIRS)}, got {pairs!r}")
    m, n, spec = robot.m, robot.n, robot.spec
    h = float(ro.t[1] - ro.t[0])
    valid = ro.valid_mask()
    filtered = pairs == "filtered"
    rows, seg, times = [], [], []
    pos_idx = list(range(m)) + list(range(2 * m, 2 * m + n))
    for b in range(ro.state.shape[0]):
        n_valid = int(valid[b].sum())
        q = ro.measured[b, :n_valid][:, pos_idx]
        d = (filtered_midpoints if filtered else differentiate_midpoints)(q, h, half_width)  # J x 3 x (m+n)
        if d.shape[0] == 0:
            continue
        k = np.arange(d.shape[0]) + half_width - 1  # sample whose ZOH interval holds the midpoint
        u = filtered_zoh(ro.u[b, :n_valid], h, half_width) if filtered else ro.u[b, k]
        theta1, alpha1 = d[:, 0, :m], d[:, 0, m:]
        theta2, alpha2 = d[:, 1, :m], d[:, 1, m:]
        theta2_dot, alpha2_dot = d[:, 2, :m], d[:, 2, m:]
        u_d, u_f = u[:, :n], u[:, n:]
        rows.append(np.concatenate([theta1, theta2, alpha1, alpha2, alpha2_dot, u_f,
                                    u_d - alpha2_dot, theta2_dot], axis=1))
        seg.append(np.full(d.shape[0], b))
        times.append(ro.t[k] + 0.5 * h)
    table = np.concatenate(rows) if rows else np.zeros((0, 3 * m + 4 * n + m))
    x_names = spec.z_names
    d_x = len(x_names)
    return Dataset(
        robot=robot.name,
        x=table[:, :d_x],
        y_alpha=table[:, d_x : d_x + n],
        y_theta=table[:, d_x + n :],
        segment=np.concatenate(seg) if seg else np.zeros(0, dtype=int),
        t=np.concatenate(times) if times else np.zeros(0),
        x_names=x_names,
        y_alpha_names=["kappa_alpha"] if n == 1 else [f"kappa_alpha_{i}" for i in range(n)],
        y_theta_names=[f"{c}_ddot" for c in spec.theta1],
        meta=meta or {},
    )


class _ProgressSensor(Sensor):
    """Pass-through sensor that drives the collection's progress bar.

    :func:`simulate` draws its bar in control steps of the whole batch ("0/300"), which says nothing about
    swings; the sensor sees every control step and the true state, so this bar counts the swings or trials that
    have ended (fallen past ``gate``) and advances with simulated time, which sets the ETA."""

    def __init__(self, inner: Sensor, robot: Robot, dt: float, duration: float, gate: float, what: str) -> None:
        super().__init__(inner.m, inner.n)
        self.inner, self.robot, self.dt, self.gate, self.what = inner, robot, dt, gate, what
        self.tracks_substeps = inner.tracks_substeps
        # the bar advances with simulated time (what the ETA needs); the count shown is of ended swings
        self.label = f"collecting {what} ({duration:g} s simulated)"
        self.bar = tqdm(total=round(duration / dt), desc=self.label, leave=False, mininterval=0.5,
                        bar_format="{desc} |{bar}| {percentage:3.0f}% [{elapsed}<{remaining}]")
        self.ended: Tensor | None = None

    def track(self, x: Tensor, h: float) -> None:
        self.inner.track(x, h)

    def reset(self, x0: Tensor) -> None:
        self.ended = torch.zeros(x0.shape[0], dtype=torch.bool)
        self.bar.set_description_str(f"{self.label}: 0/{x0.shape[0]} ended", refresh=False)
        self.inner.reset(x0)

    def __call__(self, x: Tensor) -> Tensor:
        alpha1 = x[:, 2 * self.robot.m : 2 * self.robot.m + self.robot.n]
        self.ended |= (alpha1.abs() > self.gate).any(1) | ~torch.isfinite(alpha1).all(1)
        self.bar.update(1)
        self.bar.set_description_str(f"{self.label}: {int(self.ended.sum())}/{self.ended.numel()} ended",
                                     refresh=False)
        return self.inner(x)

    def close(self) -> None:
        self.bar.close()


def _simulate_with_bar(robot: Robot, ctrl, traj, s0: Tensor, duration: float, dt: float, plant_dt: float,
                       sensor: Sensor, gate: float | None, progress: bool, what: str) -> Rollout:
    """:func:`simulate` with the collection's own bar (:class:`_ProgressSensor`) instead of the engine's."""
    if not progress:
        return simulate(robot, ctrl, traj, s0, duration, dt=dt, plant_dt=plant_dt, sensor=sensor,
                        fall_angle=gate, progress=False, desc=what)
    shown = _ProgressSensor(sensor, robot, dt, duration, robot.fall_angle if gate is None else gate,
                            f"{s0.shape[0]} {what}")
    engine_log = logging.getLogger("gpbal.sim.engine")
    level = engine_log.level
    engine_log.setLevel(logging.WARNING)  # its every-10 % lines replace a bar; this one is drawn
    try:
        return simulate(robot, ctrl, traj, s0, duration, dt=dt, plant_dt=plant_dt, sensor=shown, fall_angle=gate,
                        progress=False, desc=what)
    finally:
        engine_log.setLevel(level)
        shown.close()


def collection_sensor(robot: Robot, dt: float, quantize: bool, noise_std: tuple | None = None, seed: int = 0) -> Sensor:
    """The data-collection sensor: encoders (``quantize``) and/or white position noise, else ideal."""
    if noise_std is None and not quantize:
        return Sensor(robot.m, robot.n)
    resolution = robot.angle_resolution if quantize else torch.zeros(robot.m + robot.n, dtype=torch.float64)
    noise = None if noise_std is None else torch.tensor([float(v) for v in noise_std], dtype=torch.float64)
    return EncoderSensor(robot.m, robot.n, resolution, dt, noise_std=noise, seed=seed)


class OpenLoopCollector(OpenLoopSettings):
    """Open-loop swings under (51); the settings and their defaults: :class:`OpenLoopSettings`."""

    def collect(self, robot: Robot, seed: int, progress: bool = True) -> Dataset:
        """Simulate the swings and return the sample pool."""
        self.check_robot(robot.name, robot.m, robot.n)
        g = torch.Generator().manual_seed(seed)
        B, m, n = self.n_swings, robot.m, robot.n
        x0 = torch.zeros(B, robot.x_dim, dtype=torch.float64)
        x0[:, :m] = self.theta0 * (2 * torch.rand(B, m, generator=g, dtype=torch.float64) - 1)
        x0[:, 2 * m : 2 * m + n] = self.alpha0 * (2 * torch.rand(B, n, generator=g, dtype=torch.float64) - 1)
        x0[:, 2 * m + n :] = self.push_std * torch.randn(B, n, generator=g, dtype=torch.float64)
        phase = 100.0 * torch.rand(B, generator=g, dtype=torch.float64)
        ctrl = MultiSineExcitation([list(a) for a in self.amplitudes], [list(w) for w in self.frequencies],
                                   gate=self.gate, phase=phase)
        log.info("collecting %d open-loop swings (max %.1f s each)", B, self.max_duration)
        sensor = collection_sensor(robot, self.log_dt, self.quantize, self.position_noise_std, seed)
        ro = _simulate_with_bar(robot, ctrl, Stationary(m), robot.from_x(x0), self.max_duration, self.log_dt,
                                self.plant_dt, sensor, self.gate, progress, "swings")
        durations = np.where(ro.failed, ro.fail_time, self.max_duration)
        meta = {
            "collector": "open_loop",
            "swings": B,
            "swings_not_fallen": int((~ro.failed).sum()),
            "mean_swing_duration_s": float(durations.mean()),
            "max_swing_duration_s": float(durations.max()),
            "seed": seed,
        }
        return rollout_to_dataset(robot, ro, half_width=self.diff_half_width, meta=meta)


class TrackingTrialsCollector(TrackingTrialsSettings):
    """The EIC baseline tracks ``Sinusoid(speed, A_y, period)`` for each ``A_y`` (one trial each); the settings and
    their defaults: :class:`TrackingTrialsSettings`."""

    def _per_trial(self, name: str) -> Tensor:
        """:meth:`per_trial` as a ``B`` tensor."""
        return torch.tensor(self.per_trial(name), dtype=torch.float64)

    def collect(self, robot: Robot, seed: int, progress: bool = True) -> Dataset:
        self.check_robot(robot.name, robot.m, robot.n)
        g = torch.Generator().manual_seed(seed)
        amps = torch.tensor(self.amplitudes, dtype=torch.float64)
        B = amps.numel()
        traj = Sinusoid(speed=self.speed, amplitude=amps, period=self.period,
                        speed_amplitude=self._per_trial("speed_amplitude"),
                        speed_period=self._per_trial("speed_period"))
        ref = traj(torch.zeros(B, 1, dtype=torch.float64))
        x0 = torch.zeros(B, robot.x_dim, dtype=torch.float64)
        x0[:, : robot.m], x0[:, robot.m : 2 * robot.m] = ref.pos[:, 0], ref.vel[:, 0]
        std = torch.tensor(self.x0_std, dtype=torch.float64)
        x0 = x0 + std * torch.randn(B, robot.x_dim, generator=g, dtype=torch.float64)
        ctrl = EICController(**(self.eic or {}))
        if self.dither_amplitudes is not None:
            phase = 100.0 * torch.rand(B, generator=g, dtype=torch.float64)
            excitation = MultiSineExcitation([list(a) for a in self.dither_amplitudes],
                                             [list(w) for w in self.dither_frequencies], gate=math.inf, phase=phase)
            ctrl = DitheredController(ctrl, excitation, self._per_trial("dither_scale"))
        log.info("collecting %d EIC tracking trials of %.1f s", B, self.duration)
        ro = _simulate_with_bar(robot, ctrl, traj, robot.from_x(x0), self.duration, self.log_dt, self.plant_dt,
                                collection_sensor(robot, self.log_dt, self.quantize, self.position_noise_std, seed),
                                None, progress, "trials")
        meta = {"collector": "tracking_trials", "trials": B, "trials_fallen": int(ro.failed.sum()), "seed": seed}
        return rollout_to_dataset(robot, ro, half_width=self.diff_half_width, meta=meta)
