"""``evaluate.py``: closed-loop batch of ``eval.n_runs x len(eval.seeds)`` runs, ``results.json``,
``rollouts.npz``, figures and a tracker run."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time

import numpy as np
import torch
from omegaconf import DictConfig

from gpbal.control.models import GPControlModel
from gpbal.io import write_json, write_npz
from gpbal.metrics import aggregate, per_run_metrics, pooled_metrics
from gpbal.pipeline.common import build, build_robot, build_tracker, prepare
from gpbal.pipeline.controllers import build_controller
from gpbal.pipeline.resume import mark_complete, run_config, should_skip, write_run_config
from gpbal.pipeline.tracking import log_evaluation
from gpbal.plots import rollout_figures
from gpbal.provenance import provenance
from gpbal.runtime import retain_freed_memory
from gpbal.sim.engine import simulate
from gpbal.sim.health import mark_numerical_failures
from gpbal.sim.initial import initial_states
from gpbal.sim.sensors import make_sensor
from gpbal.theory.estimate import theorem1_for_rollout

log = logging.getLogger(__name__)


def controller_name(cfg: DictConfig) -> str:
    return str(cfg.controller.get("name") or cfg.controller.get("_target_", "controller").rsplit(".", 1)[-1])


def controller_diagnostics(ro) -> dict:
    """MPC diagnostics over all control steps of the runs that had not fallen (empty for the EIC)."""
    if "mpc_cost" not in ro.info:
        return {}
    valid = ro.valid_mask()
    out = {}
    for key in ("mpc_cost", "mpc_grad_norm", "mpc_iterations", "mpc_converged", "mpc_evaluations", "mpc_rejected",
                "sigma_alpha"):
        if key not in ro.info:
            continue
        v = ro.info[key].reshape(*valid.shape, -1).max(-1)[valid]
        finite = np.isfinite(v)  # grad_norm is NaN where the solver spent its budget (final_gradient=false)
        stats = {"mean": None, "median": None, "p95": None}
        if finite.any():
            f = v[finite]
            stats = {"mean": float(f.mean()), "median": float(np.median(f)), "p95": float(np.percentile(f, 95))}
        out[key] = stats if finite.all() else {**stats, "finite_fraction": float(finite.mean())}
    st = ro.info["solve_time_s"][:, :, ...].reshape(*valid.shape, -1)[0, :, 0]
    out["solve_time_ms"] = {"mean": 1e3 * float(st.mean()), "median": 1e3 * float(np.median(st)),
                            "p95": 1e3 * float(np.percentile(st, 95))}
    return {"mpc": out}


def failure_counts(reasons: list[str | None]) -> dict[str, int]:
    """``{"fall": 2, "non-finite MPC cost": 1}``: failed runs per kind (the time of each is in ``per_run``)."""
    kinds = [r.split(" at t=")[0] for r in reasons if r is not None]
    return {k: kinds.count(k) for k in sorted(set(kinds))}


def run_evaluate(cfg: DictConfig, out_dir: str) -> dict:
    """Evaluate ``cfg.controller`` on ``cfg.trajectory``; write results into ``out_dir``; return results."""
    obj, seeds = prepare(cfg, out_dir)
    stored = run_config(cfg)
    done = os.path.join(out_dir, "results.json")
    if should_skip(out_dir, stored, force=not obj.eval.skip_existing):
        log.info("%s: complete run of this config, skipped (eval.skip_existing=false reruns it)", out_dir)
        with open(done) as fh:
            return json.load(fh)
    torch.set_num_threads(obj.eval.threads)
    if obj.eval.retain_memory and not retain_freed_memory():  # glibc only; elsewhere large batches run slower
        log.debug("eval.retain_memory: this C library cannot keep freed memory in the heap (not glibc)")
    robot = build_robot(cfg)
    trajectory = build(cfg.trajectory, "trajectory")
    trajectory.check_robot(robot.name, robot.m)
    ev, sim = obj.eval, obj.sim
    s0, run_seeds = initial_states(robot, trajectory, obj.robot.x0_std, ev.n_runs, ev.seeds)
    sensor = make_sensor(sim.sensor, robot.m, robot.n, robot.angle_resolution, sim.dt, sim.encoder,
                         seed=seeds["eval"][0])
    controller, controller_info = build_controller(cfg, robot)
    # The rig's random effects (disturbances, bias, noise) follow the runs' first seed, as the sensor's noise does,
    # unless robot.plant sets the rig's seed: other eval.seeds are other realisations of the twin. Set after the
    # controller is built: the GPs' data collection keeps the rig stream its cache key stands for.
    if "seed" not in (cfg.robot.get("plant") or {}) and robot.rig.seed != seeds["eval"][0]:
        robot.rig = dataclasses.replace(robot.rig, seed=int(seeds["eval"][0]))
    if "data" in controller_info:  # the GPs' own seeds (checkpoint=PATH: the checkpoint's, not the config's)
        trained = controller_info["data"]
        seeds.update(data=trained["seed"], split=trained["split_seed"], fit=trained["fit_seed"])
    traj_name = type(trajectory).__name__
    mismatch = getattr(robot, "mismatch", "none")
    label = f"{controller_name(cfg)} / {traj_name} / mismatch={mismatch}"
    tracker = build_tracker(cfg, out_dir, job_type="evaluate")

    log.info("evaluating %s: %d runs x %.1f s", label, s0.shape[0], ev.duration)
    t0 = time.perf_counter()
    ro = simulate(robot, controller, trajectory, s0, ev.duration, dt=sim.dt, plant_dt=sim.plant_dt,
                  sensor=sensor, progress=ev.progress, desc=f"{robot.name} {controller_name(cfg)} ({s0.shape[0]} runs)")
    wall = time.perf_counter() - t0
    reasons = mark_numerical_failures(ro)
    for b, why in enumerate(reasons):
        if why not in (None, "fall"):
            log.warning("run %d failed: %s", b, why)
    runs = per_run_metrics(robot, ro, ev.steady_fraction)
    results = {
        "robot": robot.name,
        "controller": controller_name(cfg),
        "trajectory": traj_name,
        "mismatch": mismatch,
        "n_runs": int(s0.shape[0]),
        "n_failed": int(ro.failed.sum()),
        "metrics": aggregate(runs, ro.failed),
        # the paper's Table I / II statistic: RMS of |e(t)| over time and runs ± std of |e(t)| (docs/design.md)
        "metrics_pooled": pooled_metrics(robot, ro),
        "per_run": {**{k: v.tolist() for k, v in runs.items()}, "seed": run_seeds.tolist(),
                    "failed": ro.failed.tolist(), "failure": reasons},
        "failures": failure_counts(reasons),
        "seeds": seeds,
        "timing": {"wall_s": wall, "robot_steps_per_s": s0.shape[0] * ro.t.size / wall,
                   "control_step_ms": 1e3 * wall / ro.t.size},
        "controller_info": controller_info,
        "duration_s": ev.duration,
        "steady_fraction": ev.steady_fraction,
        "dt": sim.dt,
        "code": provenance(),  # the commit that produced these numbers (gpbal-reproduce's tables name it)
    }
    results.update(controller_diagnostics(ro))
    if ev.theorem1 and isinstance(getattr(controller, "model", None), GPControlModel):
        try:
            results["theorem1"] = theorem1_for_rollout(controller.model, controller.settings, robot, ro,
                                                       runs["e_ss"], ev.delta, controller.mpc.P_terminal)
        except (ValueError, RuntimeError) as err:  # the closed-loop results stand on their own
            log.warning("Theorem 1 estimation failed: %s", err)
            results["theorem1"] = {"error": str(err)}
    write_npz(os.path.join(out_dir, "rollouts.npz"), ro.to_npz_dict())
    write_json(done, results)
    write_run_config(out_dir, stored)
    figures = rollout_figures(robot, ro, out_dir, label=label) if ev.figures else {}
    log_evaluation(tracker, robot, ro, results, out_dir, figures)
    mark_complete(out_dir, ["rollouts.npz", "results.json", *[os.path.basename(p) for p in figures.values()]])
    m = results["metrics"]
    th, al = robot.theta_metric[0], robot.alpha_metric[0]
    log.info("%s: %s %.3f ± %.3f, %s %.3f ± %.3f, failed %d/%d", label, th, m[th]["mean"], m[th]["std"], al,
             m[al]["mean"], m[al]["std"], results["n_failed"], results["n_runs"])
    log.info("wrote %s: %s", out_dir, ", ".join(["results.json", "rollouts.npz",
                                                  *(os.path.basename(p) for p in figures.values())]))
    return results
