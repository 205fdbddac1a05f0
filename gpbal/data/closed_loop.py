"""Closed-loop training data (beyond the paper; issue 27's covariate-shift arm): the open-loop pool never visits the
balanced region the controller works in, so a GP fitted on it extrapolates there. This step fits a first pair of
GPs on the open-loop points, runs the balanced closed loop of the GP controller built from them, turns the
loop's *measured* samples into training pairs exactly as the open-loop swings are turned into them, and refits
on the union, with the training-set size unchanged.

- :func:`collect_closed_loop`: the closed loop, run as the evaluation runs it (its control period, the
  controller's own sensor), with a data tap that samples the plant at the collector's log rate; the tapped
  positions go through the collector's sensor (quantisation, position noise) and the same midpoint
  differentiation (:func:`~gpbal.data.collect.rollout_to_dataset`): same labels, inputs and frame.
- :func:`fit_with_closed_loop`: first fit, closed loop, the seeded draw of the closed-loop points, refit.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor

from gpbal.control.base import Controller
from gpbal.data.closed_loop_settings import ClosedLoopData, split_counts
from gpbal.data.collect import collection_sensor, rollout_to_dataset
from gpbal.data.dataset import Dataset
from gpbal.robots.base import Robot
from gpbal.sim.engine import Rollout, simulate
from gpbal.sim.health import mark_numerical_failures
from gpbal.sim.sensors import Sensor
from gpbal.trajectories import Trajectory

log = logging.getLogger(__name__)

__all__ = ["DataTap", "TappedLoop", "collect_closed_loop", "fit_with_closed_loop", "label_loop", "run_tapped_loop"]


class DataTap(Sensor):
    """Pass-through of the controller's sensor ``inner`` that also records the plant state every ``log_dt``.

    The engine feeds it every plant sub-step (``tracks_substeps``); the controller still sees ``inner``'s
    measurement once per control period, so the loop is the evaluation's loop. ``states`` (after the run):
    ``B x T_log x (2m+2n)``, the state at ``t = 0, log_dt, 2 log_dt, ...``.
    """

    def __init__(self, inner: Sensor, log_dt: float) -> None:
        super().__init__(inner.m, inner.n)
        self.inner, self.log_dt = inner, log_dt
        self.tracks_substeps = True
        self._elapsed = 0.0
        self._states: list[Tensor] = []

    @property
    def states(self) -> Tensor:
        return torch.stack(self._states, dim=1)

    def reset(self, x0: Tensor) -> None:
        self._elapsed, self._states = 0.0, [x0.clone()]
        self.inner.reset(x0)

    def track(self, x: Tensor, h: float) -> None:
        if self.inner.tracks_substeps:
            self.inner.track(x, h)
        self._elapsed += h
        if self._elapsed >= self.log_dt * (1 - 1e-9):
            self._elapsed -= self.log_dt
            self._states.append(x.clone())

    def __call__(self, x: Tensor) -> Tensor:
        return self.inner(x)


def collect_closed_loop(robot: Robot, controller: Controller, trajectory: Trajectory, s0: Tensor, duration: float,
                        dt: float, plant_dt: float, sensor: Sensor, data: Any, seed: int, segment_offset: int = 0,
                        progress: bool = True, half_width: int | None = None, pairs: str = "value") -> Dataset:
    """GP samples of ``B`` closed-loop runs, labelled from the measured positions as the open-loop pool is.

    Args:
        robot: the robot (its plant is simulated).
        controller: the balancing controller (reset here).
        trajectory: the reference it tracks.
        s0: ``B x S`` initial internal states.
        duration: seconds per run.
        dt, plant_dt: control period and RK4 step (the evaluation's ``sim.dt``, ``sim.plant_dt``).
        sensor: what the controller sees (the evaluation's sensor).
        data: the pool's collector settings (:class:`~gpbal.data.collector_settings.OpenLoopSettings` or
            ``TrackingTrialsSettings``): ``log_dt``, ``quantize``, ``position_noise_std``, ``diff_half_width``.
        seed: the data sensor's noise seed.
        segment_offset: added to the run index to make each run's segment id (keep them apart from the pool's).
        half_width: the derivative stencil's half width; None: the pool's (``data.diff_half_width``).
        pairs: how the inputs are taken from the stencil (:func:`~gpbal.data.collect.rollout_to_dataset`).

    Returns:
        Dataset with one segment per run, samples up to a run's fall (a run that falls keeps its earlier
        samples, as a falling swing does); ``meta`` counts runs and falls.
    """
    loop = run_tapped_loop(robot, controller, trajectory, s0, duration, dt, plant_dt, sensor, data.log_dt, progress)
    return label_loop(robot, loop, data, seed, segment_offset, half_width, pairs)


@dataclasses.dataclass(frozen=True)
class TappedLoop:
    """A closed loop with the plant state recorded at the log rate: ``rollout`` at the control period and
    ``states`` (``B x T_log x (2m+2n)``, ``T_log = T * r``), ``r`` log periods per control period, the
    ``duration`` asked for (s)."""

    rollout: Rollout
    states: Tensor
    r: int
    duration: float


def run_tapped_loop(robot: Robot, controller: Controller, trajectory: Trajectory, s0: Tensor, duration: float,
                    dt: float, plant_dt: float, sensor: Sensor, log_dt: float, progress: bool = True) -> TappedLoop:
    """The closed loop of :func:`collect_closed_loop`, before labelling (one loop can be labelled several ways)."""
    ratio = dt / log_dt
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ValueError(f"sim.dt={dt} is not a whole multiple of data.collector.log_dt={log_dt}: the "
                         "closed-loop samples are logged at the pool's rate")
    r = int(round(ratio))
    tap = DataTap(sensor, log_dt)
    ro = simulate(robot, controller, trajectory, s0, duration, dt=dt, plant_dt=plant_dt, sensor=tap,
                  progress=progress, desc=f"closed-loop data ({s0.shape[0]} runs)")
    mark_numerical_failures(ro)
    return TappedLoop(ro, tap.states[:, : ro.t.size * r], r, float(duration))


def label_loop(robot: Robot, loop: TappedLoop, data: Any, seed: int, segment_offset: int = 0,
               half_width: int | None = None, pairs: str = "value") -> Dataset:
    """GP samples of a :class:`TappedLoop` through the pool's sensor pipeline (``data``, seeded ``seed``) and
    the midpoint stencil of half width ``half_width`` (None: ``data.diff_half_width``), its ``pairs``; see
    :func:`collect_closed_loop`."""
    ro, x_true, r = loop.rollout, loop.states, loop.r
    T = x_true.shape[1]
    # the pool's sensor pipeline, sample by sample at the log rate, as simulate runs it for the swings
    data_sensor = collection_sensor(robot, data.log_dt, data.quantize, data.position_noise_std, seed)
    data_sensor.reset(x_true[:, 0])
    measured = torch.stack([data_sensor(x_true[:, k]) for k in range(T)], dim=1).numpy()
    logged = Rollout(
        t=np.arange(T) * data.log_dt, state=x_true.numpy(), measured=measured,
        reference=np.repeat(ro.reference, r, axis=1), reference_acc=np.repeat(ro.reference_acc, r, axis=1),
        alpha_d=np.repeat(ro.alpha_d, r, axis=1),
        u=np.repeat(ro.u, r, axis=1),  # the input is held over the control period: over r log periods
        failed=ro.failed, fail_time=ro.fail_time)
    meta = {"collector": "closed_loop", "runs": int(x_true.shape[0]), "runs_fallen": int(ro.failed.sum()),
            "duration_s": loop.duration, "seed": int(seed),
            "alpha_names": list(robot.spec.alpha1)}
    w = data.diff_half_width if half_width is None else half_width
    meta["diff_half_width"] = int(w)
    if pairs != "value":  # the pool's pairs leave the meta as it was
        meta["pairs"] = pairs
    ds = rollout_to_dataset(robot, logged, half_width=w, meta=meta, pairs=pairs)
    ds.segment = ds.segment + int(segment_offset)
    return ds


def fit_with_closed_loop(fit: Callable[..., tuple[dict, dict]], ds: Dataset, n_train: int, closed: ClosedLoopData,
                         run_closed_loop: Callable[[dict], Dataset]) -> tuple[dict, dict]:
    """First fit on the open-loop points, the closed loop of its controller, refit on the union of ``n_train``.

    Args:
        fit: ``fit(ds, n_open, extra_train=None, hypers_of=None, extra_noise="pool") -> (gps, metrics)``: the
            pipeline's fit (:func:`~gpbal.training.fit_control_gps` with its split, inputs, frame and fit settings
            bound): the first ``n_open`` points of the draw, plus ``extra_train`` when given; with ``hypers_of``,
            those GPs' hyper-parameters instead of a fit (``closed.hypers == "first"``), and with
            ``extra_noise="fit"`` the extra samples' own noise level (``closed.noise``).
        ds: the open-loop pool.
        n_train: the training-set size ``N``, both parts counted.
        closed: the step's settings (``closed.on``).
        run_closed_loop: ``gps -> Dataset``: builds the controller from the first fit's GPs and runs its
            closed loop (:func:`collect_closed_loop`).

    Returns:
        ``(gps, metrics)`` of the refit; ``metrics["closed_loop"]`` holds the counts, the closed-loop runs and
        the first fit's held-out scores and input modes.
    """
    n_open, n_closed = split_counts(n_train, closed.fraction)
    log.info("closed-loop data: first fit on %d open-loop points, then %d of %d runs x %g s of its closed loop",
             n_open, n_closed, closed.n_runs, closed.duration)
    first, first_metrics = fit(ds, n_open)
    pool = run_closed_loop(first)
    if len(pool) < n_closed:
        raise ValueError(f"data.closed_loop: the closed loop gave {len(pool)} samples ({pool.meta.get('runs_fallen')}"
                         f" of {closed.n_runs} runs fell), {n_closed} wanted: raise data.closed_loop.n_runs or "
                         "duration, or lower the fraction")
    rng = np.random.default_rng(closed.seed)
    extra = pool.subset(np.sort(rng.choice(len(pool), size=n_closed, replace=False)))
    gps, metrics = fit(ds, n_open, extra_train=extra, hypers_of=first if closed.hypers == "first" else None,
                       extra_noise=closed.noise)
    alpha = np.abs(extra.columns(list(pool.meta["alpha_names"])))  # the balance angles: small if balanced
    metrics["closed_loop"] = {
        **dataclasses.asdict(closed), "trajectory": None,  # the trajectory stands in the checkpoint's config
        "n_open": n_open, "n_closed": n_closed, "pool_samples": len(pool),
        "runs_fallen": int(pool.meta.get("runs_fallen", 0)),
        "alpha_abs_max": float(alpha.max()) if alpha.size else None,
        "alpha_abs_rms": float(np.sqrt(np.mean(alpha**2))) if alpha.size else None,
        "first_fit": {name: {"heldout": first_metrics[name]["heldout"], "modes": first_metrics[name]["modes"]}
                      for name in ("gp_alpha", "gp_theta")},
    }
    return gps, metrics
