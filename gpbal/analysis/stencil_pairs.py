"""How well the closed-loop training pairs carry the plant's gp_theta relation, per derivative stencil.

A GP learns ``theta2_dot = f(inputs)`` from pairs whose inputs and label are both differentiated from measured
angles. On a balanced loop the accelerations are small (fig10a: alpha2_dot std 1.3-2 rad/s^2) while white
position noise comes out of the stencil as ``s ||C_2||`` on every acceleration (10 rad/s^2 at the pool's
``w = 3``), so a noisy ``alpha2_dot`` *input* attenuates the slope a regression finds in it (errors in
variables) however many pairs there are. A longer stencil cuts that noise and smooths the loop's ZOH
accelerations; both the label and the inputs are smoothed by the same linear filter, so the pairs stay nearly
consistent until the window spans the loop's own motion.

This module measures that trade on a loop with a known plant (the simulator's): for each stencil half width it
runs the same closed loop, labels it through an exact sensor and through the pool's, and reports

- ``pair_rms_theta`` / ``pair_rms_kappa``: RMS of label minus the plant's function at the pair's *estimated*
  inputs (what a perfect regressor on these pairs could not remove);
- ``slope_ratio``: per gp_theta input, the least-squares slope of the labels in the inputs over the slope of the
  plant's function at the same inputs (1 = the relation is kept; errors in variables pull it toward 0);
- ``noise_theta``: the stencil's noise on an acceleration (:func:`~gpbal.data.derivatives.stencil_noise_std`).

CLI (Hydra overrides of the evaluate config; the EIC baseline runs the loop)::

    python -m gpbal.analysis.stencil_pairs experiment=fig10a --widths 3 10 15 20 --runs 4 --duration 6

``pairs=filtered`` (:func:`~gpbal.data.derivatives.filtered_midpoints`) takes every input through the label's
own averaging kernel; the table compares it with the pool's value-and-slope pairs.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np
import torch

from gpbal.control.base import Controller
from gpbal.control.models import OracleControlModel
from gpbal.data.closed_loop import label_loop, run_tapped_loop
from gpbal.data.closed_loop_settings import PAIRS
from gpbal.data.dataset import Dataset
from gpbal.data.derivatives import stencil_noise_std
from gpbal.robots.base import Robot
from gpbal.sim.sensors import Sensor
from gpbal.trajectories import Trajectory

__all__ = ["pair_quality", "stencil_pairs"]


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v**2)))


def _slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares ``d x p`` slopes of ``y`` (``S x p``) in ``x`` (``S x d``), with an intercept."""
    design = np.concatenate([np.ones((x.shape[0], 1)), x], axis=1)
    return np.linalg.lstsq(design, y, rcond=None)[0][1:]


def pair_quality(robot: Robot, ds: Dataset, theta_inputs: list[str]) -> dict[str, Any]:
    """The pairs of ``ds`` against the plant: pair errors of both GPs' labels and gp_theta's slope ratios.

    Args:
        robot: the robot whose plant (the truth) is simulated.
        ds: ``S`` samples with ``ds.x`` in the robot's ``z`` columns (``S x (3m+2n)``).
        theta_inputs: gp_theta's input columns (a subset of ``ds.x_names``).

    Returns:
        ``{"n", "pair_rms_theta", "pair_rms_kappa", "slope_ratio": {column: ratio}, "corr"}``; ``corr`` is the
        correlation matrix of the inputs (collinear inputs make the slopes fragile).
    """
    missing = [c for c in theta_inputs if c not in ds.x_names]
    if missing:
        raise ValueError(f"theta_inputs {missing} are not columns of the dataset ({ds.x_names})")
    z = torch.as_tensor(ds.x, dtype=torch.float64)
    truth = OracleControlModel(robot.plant)
    with torch.no_grad():
        f_theta, kappa = truth.theta_accel_mean(z).numpy(), truth.kappa_mean(z).numpy()
    x = ds.columns(list(theta_inputs))
    label_slopes, truth_slopes = _slopes(x, ds.y_theta), _slopes(x, f_theta)
    ratio = label_slopes / np.where(np.abs(truth_slopes) > 1e-12, truth_slopes, np.nan)
    return {
        "n": len(ds),
        "pair_rms_theta": _rms(ds.y_theta - f_theta),
        "pair_rms_kappa": _rms(ds.y_alpha - kappa),
        # one ratio per input (the first gp_theta output's; the Furuta and the cart-pole have one)
        "slope_ratio": {c: float(ratio[j, 0]) for j, c in enumerate(theta_inputs)},
        "corr": np.corrcoef(x, rowvar=False).round(3).tolist() if x.shape[1] > 1 else [[1.0]],
    }


def stencil_pairs(robot: Robot, controller: Controller, trajectory: Trajectory, s0: torch.Tensor, duration: float,
                  dt: float, plant_dt: float, sensor: Sensor, data: Any, widths: list[int], theta_inputs: list[str],
                  seed: int = 0, pairs: tuple[str, ...] = ("value",)) -> list[dict[str, Any]]:
    """One closed loop, labelled at every half width in ``widths``, through an exact sensor and ``data``'s.

    Args:
        robot, controller, trajectory: the loop (run once; every labelling reads the same runs).
        s0: ``B x S`` initial internal states.
        duration, dt, plant_dt: as :func:`~gpbal.data.closed_loop.collect_closed_loop`.
        sensor: what the controller sees.
        data: the pool's collector settings (``log_dt``, ``quantize``, ``position_noise_std``).
        widths: stencil half widths (each ``>= 2``).
        theta_inputs: gp_theta's input columns.
        seed: the data sensor's noise seed.
        pairs: the ways of taking the inputs from the stencil to compare
            (:func:`~gpbal.data.collect.rollout_to_dataset`).

    Returns:
        One row per (pairs, width, sensor): ``{"pairs", "w", "sensor": "exact" | "noisy", "noise_theta",
        **pair_quality}``.
    """
    bad = [w for w in widths if int(w) < 2]
    if bad:
        raise ValueError(f"widths {bad}: a midpoint stencil needs a half width >= 2")
    unknown = [p for p in pairs if p not in PAIRS]
    if unknown:
        raise ValueError(f"pairs {unknown}: each must be one of {list(PAIRS)}")
    exact = dataclasses.replace(data, quantize=False, position_noise_std=None)  # None: no position noise
    q = float(robot.angle_resolution.reshape(-1)[0]) if data.quantize else 0.0
    noise = 0.0 if data.position_noise_std is None else float(data.position_noise_std[0])
    s = float(np.sqrt(noise**2 + q**2 / 12))  # the first angle's (the noise level the table reports)
    loop = run_tapped_loop(robot, controller, trajectory, s0, duration, dt, plant_dt, sensor, data.log_dt, False)
    rows = []
    for mode, w in ((mode, w) for mode in pairs for w in widths):
        for name, settings in (("exact", exact), ("noisy", data)):
            ds = label_loop(robot, loop, settings, seed=seed, half_width=int(w), pairs=mode)
            rows.append({"pairs": mode, "w": int(w), "sensor": name,
                         "noise_theta": float(stencil_noise_std(data.log_dt, int(w), noise_std=s if name == "noisy"
                                                                else 0.0)[2]),
                         **pair_quality(robot, ds, theta_inputs)})
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: one line per (pairs, width, sensor)."""
    cols = list(rows[0]["slope_ratio"]) if rows else []
    head = ["pairs", "w", "sensor", "samples", "stencil noise on q̈₁", "pair RMS θ̈", "pair RMS κ_α"] + [
        f"slope ratio {c}" for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([r["pairs"], str(r["w"]), r["sensor"], str(r["n"]), f"{r['noise_theta']:.3g}",
                                        f"{r['pair_rms_theta']:.3g}", f"{r['pair_rms_kappa']:.3g}"]
                                       + [f"{r['slope_ratio'][c]:.3f}" for c in cols]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--widths", type=int, nargs="+", default=[3, 10, 15, 20])
    parser.add_argument("--runs", type=int, default=4, help="closed-loop runs (initial states of seed --seed)")
    parser.add_argument("--duration", type=float, default=6.0, help="seconds per run")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--pairs", nargs="+", default=list(PAIRS), choices=list(PAIRS))
    parser.add_argument("--out", default=None, help="also write the rows as JSON here")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the evaluate config")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.duration <= 0:
        parser.error(f"--runs {args.runs} and --duration {args.duration} must be positive")
    if min(args.widths) < 2:
        parser.error(f"--widths {args.widths}: each half width must be >= 2")
    from omegaconf import OmegaConf

    from gpbal.config.compose import compose_config
    from gpbal.control.eic import EICController
    from gpbal.io import write_json
    from gpbal.pipeline.common import build_robot, gp_input_columns
    from gpbal.pipeline.nodes import build
    from gpbal.sim.initial import initial_states
    from gpbal.sim.sensor_settings import EncoderSettings
    from gpbal.sim.sensors import make_sensor

    torch.set_default_dtype(torch.float64)
    cfg = compose_config("evaluate", args.overrides)
    robot = build_robot(cfg)
    cols = gp_input_columns(cfg)
    theta_inputs = (cols.get("gp_theta") if isinstance(cols, dict) else cols) or list(robot.gp_inputs or
                                                                                      robot.spec.z_names)
    trajectory = build(cfg.trajectory, "trajectory")
    x0_std = cfg.robot.get("x0_std")
    s0, _ = initial_states(robot, trajectory, None if x0_std is None else list(x0_std), args.runs, [args.seed])
    encoder = EncoderSettings(**OmegaConf.to_container(cfg.sim.encoder, resolve=True))
    sensor = make_sensor(cfg.sim.sensor, robot.m, robot.n, robot.angle_resolution, cfg.sim.dt, encoder,
                         seed=args.seed)
    rows = stencil_pairs(robot, EICController(), trajectory, s0, args.duration, cfg.sim.dt, cfg.sim.plant_dt, sensor,
                         build(cfg.data.collector, "data.collector"), args.widths, list(theta_inputs), args.seed,
                         tuple(args.pairs))
    if args.out:
        write_json(args.out, {"overrides": args.overrides, "runs": args.runs, "duration_s": args.duration,
                              "seed": args.seed, "theta_inputs": list(theta_inputs), "rows": rows})
    print(table(rows))


if __name__ == "__main__":
    main()
