"""Same-behaviour check of the learning controller: short closed loops saved to an ``.npz``, and two such files
compared.

    python benchmarks/same_behaviour.py record --out old.npz [--models gp oracle] [--cache-dir DIR]
    python benchmarks/same_behaviour.py compare old.npz new.npz

``record`` runs the learning controller as ``evaluate.py`` builds it (``conf/evaluate.yaml`` and the overrides
below) on the Furuta (composite sine) and the bikebot (circle, ``gp.frame=heading``), at B = 1 for 30 control
steps and B = 64 for 10, with each robot's default solver (linearised Gauss-Newton) and with L-BFGS
(``controller/solver=lbfgs``), and stores every closed loop's states, inputs, balance profile ``alpha_d``, the
controller's per-step diagnostics (MPC cost, gradient norm, iterations, evaluations, ...; not the solve times)
and, for the GP models, the Theorem 1 quantities of :func:`gpbal.theory.estimate.theorem1_for_rollout`.
``--models oracle`` (the plant's analytic model, no GP training) is the quick first check.

``compare`` prints one JSON object: per case and array the largest absolute difference and whether the two are
bit-identical, and the overall verdict. Run ``record`` with the old checkout first on ``PYTHONPATH`` and the same
``--cache-dir`` for both (checkpoints are keyed by the config, not the code, so both load the same GPs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROBOTS = {
    "furuta": ["controller=gpmpc", "trajectory=composite_sine"],
    "bikebot": ["robot=bikebot", "gp.frame=heading", "controller=gpmpc", "trajectory=circle"],
}
SOLVERS = {"default": [], "lbfgs": ["controller/solver=lbfgs"]}
#: (B, control steps)
SIZES = ((1, 30), (64, 10))
#: per-step diagnostics that are wall times, not behaviour
TIMES = ("solve_time_s",)


#: the GP fit every recording uses, whatever the checkout's default: one marginal-likelihood start without the
#: on/off patterns, the default of the reference recordings (e0443ef). A field an old checkout lacks is left out.
PINNED_FIT = {"restarts": 1, "mode_starts": False, "screen_n": None}


def record_case(overrides: list[str], B: int, steps: int) -> dict[str, np.ndarray]:
    """The closed loop of ``B`` robots for ``steps`` control steps as ``evaluate.py`` builds it from
    ``overrides``: flat arrays keyed ``states``, ``inputs``, ``alpha_d``, ``info/<key>``, ``theorem1/<key>``."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from gpbal.cli import config_dir
    from gpbal.config.schema import register_configs
    from gpbal.config.seeds import resolve_seeds
    from gpbal.control.models import GPControlModel
    from gpbal.metrics import per_run_metrics
    from gpbal.pipeline.common import build, build_robot
    from gpbal.pipeline.controllers import build_controller
    from gpbal.sim.engine import simulate
    from gpbal.sim.initial import initial_states
    from gpbal.theory.estimate import theorem1_for_rollout

    register_configs()
    GlobalHydra.instance().clear()
    # the conf/ of whichever gpbal is imported (PYTHONPATH), so an old checkout runs with its own presets
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        cfg = compose("evaluate", overrides=[*overrides, "logger=none"])
    for key, value in PINNED_FIT.items():  # the same GPs on every checkout: the check is of the controller
        if key in cfg.gp.fit:
            cfg.gp.fit[key] = value
    resolve_seeds(cfg)
    robot = build_robot(cfg)
    traj = build(cfg.trajectory, "trajectory")
    controller, _ = build_controller(cfg, robot)
    s0, _ = initial_states(robot, traj, cfg.robot.x0_std, B, [0])
    dt = cfg.sim.dt
    ro = simulate(robot, controller, traj, s0, duration=steps * dt, dt=dt, plant_dt=cfg.sim.plant_dt,
                  progress=False)
    out = {"states": ro.state, "inputs": ro.u, "alpha_d": ro.alpha_d, "failed": ro.failed}
    for k, v in ro.info.items():
        if k not in TIMES:
            out[f"info/{k}"] = v
    if isinstance(getattr(controller, "model", None), GPControlModel):
        runs = per_run_metrics(robot, ro, cfg.eval.steady_fraction)
        t1 = theorem1_for_rollout(controller.model, controller.settings, robot, ro, runs["e_ss"], cfg.eval.delta,
                                  controller.mpc.P_terminal)
        for k, v in t1.items():
            if isinstance(v, (int, float, bool, list)) or isinstance(v, np.ndarray):
                try:
                    out[f"theorem1/{k}"] = np.asarray(v, dtype=np.float64)
                except (TypeError, ValueError):
                    pass
    return {k: np.asarray(v) for k, v in out.items()}


def record(args: argparse.Namespace) -> None:
    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(1)
    arrays: dict[str, np.ndarray] = {}
    timing = {}
    for model in args.models:
        for robot, base in ROBOTS.items():
            if args.robots and robot not in args.robots:
                continue
            for solver, extra in SOLVERS.items():
                if args.solvers and solver not in args.solvers:
                    continue
                for B, steps in SIZES:
                    name = f"{model}/{robot}/{solver}/B{B}"
                    overrides = [*base, *extra, f"controller.model={model}", f"paths.cache_dir={args.cache_dir}"]
                    t0 = time.perf_counter()
                    case = record_case(overrides, B, steps)
                    timing[name] = time.perf_counter() - t0
                    print(f"{name}: {timing[name]:.1f} s", file=sys.stderr, flush=True)
                    arrays.update({f"{name}/{k}": v for k, v in case.items()})
                    save(arrays, args.out)  # after every case: a long run keeps what it finished
    print(json.dumps({"out": str(args.out), "wall_s": timing}, indent=1))


def save(arrays: dict[str, np.ndarray], out: Path) -> None:
    """Write ``arrays`` to ``out`` atomically."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(out)


def compare(args: argparse.Namespace) -> None:
    a, b = np.load(args.old), np.load(args.new)
    keys = sorted(set(a.files) & set(b.files))
    # a run may record a subset of the cases (--models, --robots, --solvers): the verdict is over the common ones
    missing = sorted({"/".join(k.split("/")[:4]) for k in set(a.files) ^ set(b.files)})
    cases: dict[str, dict] = {}
    worst = 0.0
    identical = bool(keys)
    for k in keys:
        x, y = a[k].astype(np.float64), b[k].astype(np.float64)
        case = "/".join(k.split("/")[:4])
        row = cases.setdefault(case, {"max_abs_diff": 0.0, "bit_identical": True, "worst_array": None})
        if x.shape != y.shape:
            d, same = float("inf"), False
        else:
            same = bool(np.array_equal(x, y, equal_nan=True))
            both = np.isfinite(x) & np.isfinite(y)
            d = float(np.abs(x - y)[both].max()) if both.any() else 0.0
            if not np.array_equal(np.isfinite(x), np.isfinite(y)):
                d = float("inf")
        if d > row["max_abs_diff"] or (not same and row["worst_array"] is None):
            row["max_abs_diff"], row["worst_array"] = max(d, row["max_abs_diff"]), k.split("/", 4)[-1]
        row["bit_identical"] &= same
        identical &= same
        worst = max(worst, d)
    print(json.dumps({"old": str(args.old), "new": str(args.new), "bit_identical": identical,
                      "max_abs_diff": worst, "within_1e-12": worst <= 1e-12, "cases_in_one_file_only": missing,
                      "cases": cases}, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("--out", type=Path, required=True)
    rec.add_argument("--models", nargs="+", default=["gp"], choices=["gp", "oracle"])
    rec.add_argument("--robots", nargs="*", default=None, choices=sorted(ROBOTS))
    rec.add_argument("--solvers", nargs="*", default=None, choices=sorted(SOLVERS))
    rec.add_argument("--cache-dir", default="outputs/cache")
    cmp = sub.add_parser("compare")
    cmp.add_argument("old", type=Path)
    cmp.add_argument("new", type=Path)
    args = parser.parse_args()
    record(args) if args.cmd == "record" else compare(args)


if __name__ == "__main__":
    main()
