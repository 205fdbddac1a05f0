"""Where the MPC solve's cost evaluations go: per control step, the evaluations, rejected line-search trials and
iterations of the configured solver in closed loop, and at recorded problems the cost's make-up and scaling.

    python benchmarks/solver_profile.py robot=bikebot controller=oracle trajectory=circle --steps 40 --runs 2
    python benchmarks/solver_profile.py robot=bikebot controller=oracle trajectory=straight \
        controller/solver=gauss_newton controller.solver.max_iter=15 --out benchmarks/results/profile.json

Positional arguments are Hydra overrides of ``conf/evaluate.yaml`` (the controller is built as ``evaluate.py``
builds it; ``controller.mpc.compile`` is forced off: the profile is about counts, not speed). Per recorded
problem (every ``--check-every``-th step, first run): the share of the accepted cost held by the soft bounds
(``alpha_d_max`` and ``input_bound``/``data_bound`` penalties), the gradient norm over the ``w`` and the ``u_f``
decisions, and the spread of the Gauss-Newton matrix's diagonal and its condition number (how badly scaled the
decisions are for a first-order step).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

# this checkout's gpbal and conf, not whichever one the venv has installed
ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(Path(__file__).resolve().parent)]
from control_latency import RecordingController  # noqa: E402
from flops import load_average  # noqa: E402
from mpc_solve import emit, git_state  # noqa: E402

from gpbal.control.cost_terms import excess  # noqa: E402
from gpbal.control.mpc import GPMPC  # noqa: E402


def _stats(v: list[float]) -> dict:
    v = sorted(v)
    return {"mean": statistics.fmean(v), "median": statistics.median(v), "p95": v[int(0.95 * (len(v) - 1))],
            "max": v[-1]}


def problem_profile(controller: RecordingController, problem: tuple) -> dict:
    """Make-up and scaling of the cost at the accepted point of one recorded problem (its first run)."""
    mpc, s = controller.mpc, controller.settings
    theta0, alpha0, alpha_dk, ref, dec0 = (t[:1] for t in problem[:5])
    x = mpc.solve(theta0, alpha0, alpha_dk, ref, dec0).result.x
    args = (theta0, alpha0, alpha_dk, ref)

    def cost_with(**kw) -> float:
        other = GPMPC(controller.model, replace(s, execution=replace(s.execution, compile=False), **kw), controller.dt,
                      terminal_frame=controller.robot.error_frame, u_low=controller.robot.u_low,
                      u_high=controller.robot.u_high)
        other.P_terminal = mpc.P_terminal
        with torch.no_grad():
            return float(other.cost(x, *args)[0])

    total = cost_with()
    no_ad = cost_with(alpha_d_weight=0.0)
    no_bounds = cost_with(alpha_d_weight=0.0, input_weight=0.0)
    with torch.enable_grad():
        xr = x.detach().requires_grad_(True)
        (g,) = torch.autograd.grad(mpc.cost(xr, *args).sum(), xr)
    g = g.reshape(-1, mpc.m)
    H = mpc.gauss_newton_matrix(x, *args)[0]
    diag = H.diagonal().reshape(-1, mpc.m)
    ev = torch.linalg.eigvalsh(0.5 * (H + H.T))
    every = max(1, diag.shape[0] // 7)  # a few horizon steps: how the scaling changes along the plan
    with torch.no_grad():
        dec = x.reshape(1, -1, mpc.m)
        theta, _, ad = mpc.rollout(dec, theta0, alpha_dk, with_cov=False)
        active_ad = int((ad[..., : mpc.n].abs() > s.alpha_d_max).sum())
        active_u = 0
        if mpc.u_bounds is not None:
            z = mpc._plan_inputs(dec, theta[:, :-1], ad[:, :-1], *args[:3])
            active_u = int((excess(mpc._implied_inputs(z, mpc.model.kappa_mean(z), dec), *mpc.u_bounds) > 0).sum())
    return {"cost": total, "share_alpha_d_bound": (total - no_ad) / total,
            "share_input_data_bounds": (no_ad - no_bounds) / total,
            "active_alpha_d_bound_terms": active_ad, "active_input_bound_terms": active_u,
            "grad_norm_w": float(g[:, : mpc.n].norm()), "grad_norm_uf": float(g[:, mpc.n :].norm()),
            "gn_diag_w_median": float(diag[:, : mpc.n].median()),
            "gn_diag_uf_median": float(diag[:, mpc.n :].median()),
            "horizon_steps_sampled": list(range(0, diag.shape[0], every)),
            "gn_diag_w_by_step": diag[::every, : mpc.n].flatten().tolist(),
            "gn_diag_uf_by_step": diag[::every, mpc.n :].flatten().tolist(),
            "grad_w_by_step": g[::every, : mpc.n].abs().flatten().tolist(),
            "grad_uf_by_step": g[::every, mpc.n :].abs().flatten().tolist(),
            "gn_diag_max_over_min": float(diag.max() / diag.min().clamp_min(1e-300)),
            "gn_condition": float(ev.max() / ev.min().clamp_min(1e-300))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("overrides", nargs="*")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--check-every", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    from hydra import compose, initialize_config_dir

    from gpbal.config.schema import register_configs
    from gpbal.config.seeds import resolve_seeds
    from gpbal.pipeline.common import build, build_robot
    from gpbal.pipeline.controllers import build_controller
    from gpbal.sim.engine import simulate
    from gpbal.sim.initial import initial_states

    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(args.threads)
    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("evaluate", overrides=[*args.overrides, "controller.mpc.execution.compile=false", "logger=none"])
    resolve_seeds(cfg)  # the derived seeds evaluate.py fixes: the same data, GP cache entry and initial states
    robot = build_robot(cfg)
    traj = build(cfg.trajectory, "trajectory")
    s0, _ = initial_states(robot, traj, cfg.robot.x0_std, args.runs, [0])
    built, _ = build_controller(cfg, robot)
    controller = RecordingController(built.model, built.settings, robust=built.robust)
    s = built.settings
    out = {"benchmark": "solver_profile", "overrides": args.overrides, "solver": type(s.solver).__name__,
           "max_iter": getattr(s.solver, "max_iter", None),
           "runs": args.runs, "steps": args.steps, "torch_threads": torch.get_num_threads(),
           "load_average_start": load_average(), **git_state()}
    t0 = time.perf_counter()
    ro = simulate(robot, controller, traj, s0, duration=args.steps * cfg.sim.dt, dt=cfg.sim.dt,
                  plant_dt=cfg.sim.plant_dt, progress=False)
    out["closed_loop_wall_s"] = time.perf_counter() - t0
    out["falls"] = int(ro.failed.sum())
    for key in ("mpc_evaluations", "mpc_rejected", "mpc_iterations"):
        if key in ro.info:
            out[key.removeprefix("mpc_") + "_per_solve"] = _stats(torch.as_tensor(ro.info[key])[0].tolist())
    out["problems"] = [problem_profile(controller, p) for p in controller.problems[:: args.check_every]]
    out["load_average_end"] = load_average()
    emit(out, args.out)


if __name__ == "__main__":
    main()
