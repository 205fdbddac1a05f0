"""Closed-loop control-step latency and throughput of the learning controller, with the accuracy it gives up.

    python benchmarks/control_latency.py                                  # B = 1 and 1024, N = 800
    python benchmarks/control_latency.py --batches 1 --solver gauss_newton lbfgs --variance exact lowrank
    python benchmarks/control_latency.py --batches 1 --steps 200 --out benchmarks/results/latency.json
    python benchmarks/control_latency.py --config robot=bikebot gp.frame=heading controller=gpmpc \
        trajectory=circle -- --batches 1 --compile --no-final-gradient      # any robot, as evaluate.py builds it

With ``--config``, the words up to ``--`` are Hydra overrides of ``conf/evaluate.yaml``: robot, reference, GPs
(the cached checkpoint evaluate.py trains or loads), MPC weights and initial-condition spread come from that
config, and ``--solver`` / ``--max-iter`` / ``--compile`` / ``--trust-radius`` replace its solver settings.

Unlike ``mpc_solve.py`` (cold-started solves), this runs the controller in closed loop on the Furuta (composite
sine, N = 800 GPs on the open-loop pool, H = 27), so every solve is warm-started from the shifted previous plan,
as on the robot. Per configuration it reports the median / p95 wall time of a control step's MPC solve
(``solve_time_s`` from the controller), the closed-loop robot-steps per second (plant integration included),
and, for a sample of the recorded steps, the cost the controller accepted against a fully converged solve of the
same problem (Gauss-Newton, 50 iterations, ``gtol = 1e-10``): the "within 1 % of converged" criterion of issue 6.
Prints one JSON object. Rows with B >= 256 also count the executed flops of one warm-started solve and report
the achieved GFLOP/s against the fp64 GEMM peak measured at the start of the same run.

The default GPs have fixed hyper-parameters (lengthscales = the inputs' standard deviations), which is
reproducible without a fit but not what the controller runs: their low-rank variance needs rank 512 / 800 for
1e-3 relative error, against 64 / 128 for the MLL-fitted N = 800 GPs of ``evaluate.py``. ``--checkpoint PATH``
benchmarks a fitted checkpoint instead.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

# this checkout's gpbal, not whichever one the venv has installed (git_state reports this checkout)
sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
from flops import OpCounter, count_flops, dispatch_overhead, load_average, machine_peaks  # noqa: E402
from mpc_solve import build_model, emit, git_state  # noqa: E402

from gpbal.control.learning import LearningController  # noqa: E402
from gpbal.control.mpc import ExecutionSettings, MPCSettings  # noqa: E402
from gpbal.control.solvers import LBFGS, GaussNewton  # noqa: E402
from gpbal.provenance import cpu_model  # noqa: E402
from gpbal.robots.furuta import Furuta  # noqa: E402
from gpbal.runtime import retain_freed_memory  # noqa: E402
from gpbal.sim.engine import simulate  # noqa: E402
from gpbal.sim.initial import initial_states  # noqa: E402
from gpbal.trajectories import CompositeSine  # noqa: E402


class RecordingController(LearningController):
    """The learning controller, keeping every MPC problem it solved and the cost it accepted."""

    def reset(self, robot, trajectory, y0, dt) -> None:
        super().reset(robot, trajectory, y0, dt)
        self.problems: list[tuple] = []
        solve = self.mpc.solve

        def recording_solve(theta0, alpha0, alpha_dk, ref, dec0, **kwargs):
            plan = solve(theta0, alpha0, alpha_dk, ref, dec0, **kwargs)
            self.problems.append((theta0.clone(), alpha0.clone(), alpha_dk.clone(), ref.clone(), dec0.clone(),
                                  plan.result.cost.clone()))
            return plan

        self.mpc.solve = recording_solve


class CountingController(LearningController):
    """The learning controller, counting the tensor operations of its MPC solves after the first ``warmup``."""

    warmup = 5

    def reset(self, robot, trajectory, y0, dt) -> None:
        super().reset(robot, trajectory, y0, dt)
        self.ops, self.counted, self.calls = 0, 0, 0
        solve = self.mpc.solve

        def counting_solve(*args, **kwargs):
            self.calls += 1
            if self.calls <= self.warmup:
                return solve(*args, **kwargs)
            with OpCounter() as counter:
                plan = solve(*args, **kwargs)
            self.ops += counter.ops
            self.counted += 1
            return plan

        self.mpc.solve = counting_solve


def solve_operations(robot, model, settings: MPCSettings, B: int, traj, x0_std, dt: float, steps: int = 30) -> dict:
    """Tensor operations (aten dispatches, views included) per MPC solve over ``steps`` closed-loop steps after
    :attr:`CountingController.warmup` uncounted ones: the host-independent size of a small-batch control step,
    whose time is about its operations times the same run's ``dispatch_overhead``. Counted outside inference
    mode (``ExecutionSettings.inference_mode``), where a dispatch mode sees every operation ``matmul`` dispatches."""
    s0, _ = initial_states(robot, traj, x0_std, B, [0])
    controller = CountingController(model, with_execution(settings, inference_mode=False))
    simulate(robot, controller, traj, s0, duration=(steps + controller.warmup) * dt, dt=dt, progress=False)
    return {"ops_per_solve": controller.ops / max(controller.counted, 1), "ops_solves_counted": controller.counted}


def converged_cost_ratio(controller: RecordingController, every: int, skip: int, rows: int | None = None) -> dict:
    """Accepted cost / fully converged cost on every ``every``-th recorded problem after the first ``skip``
    (only its first ``rows`` robots when given: a converged re-solve of all 1024 would dominate the run)."""
    robot = controller.robot
    s = controller.settings
    gn = s.solver if isinstance(s.solver, GaussNewton) else GaussNewton(gradient="autograd")
    converged = with_execution(replace(s, solver=replace(gn, max_iter=50, gtol=1e-10, ftol=1e-15)), compile=False)
    ref_mpc = type(controller.mpc)(controller.model, converged, controller.dt,
                                   terminal_frame=robot.error_frame, u_low=robot.u_low, u_high=robot.u_high)
    ref_mpc.P_terminal = controller.mpc.P_terminal
    ratios = []
    for problem in controller.problems[skip::every]:
        theta0, alpha0, alpha_dk, ref, dec0, cost = (t[:rows] for t in problem)
        best = ref_mpc.solve(theta0, alpha0, alpha_dk, ref, dec0).result.cost
        best = torch.minimum(best, cost)  # the reference solve may stop above a point the controller reached
        ratios.extend((cost / best).tolist())
    ratios.sort()
    return {"problems_checked": len(ratios), "cost_ratio_median": statistics.median(ratios),
            "cost_ratio_p95": ratios[int(0.95 * (len(ratios) - 1))], "cost_ratio_max": ratios[-1],
            "fraction_within_1pct": sum(r <= 1.01 for r in ratios) / len(ratios)}


def solve_flops(controller: RecordingController, peak_gflops: float, repeats: int = 3) -> dict:
    """Executed flops (forward and backward, aten level) of the last recorded warm-started solve, its median
    time over ``repeats`` re-solves, and the achieved GFLOP/s as a fraction of ``peak_gflops``. The flops are
    counted outside inference mode (a dispatch mode misses the products ``matmul`` dispatches in it), the time is
    taken in the solve's own mode."""
    problem = controller.problems[-1][:5]
    mpc, settings = controller.mpc, controller.mpc.s
    mpc.s = with_execution(settings, inference_mode=False)
    try:
        flops = count_flops(lambda: mpc.solve(*problem)).total
    finally:
        mpc.s = settings
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        controller.mpc.solve(*problem)
        times.append(time.perf_counter() - t0)
    t = statistics.median(times)
    return {"solve_flops_executed": flops, "solve_s_flops_run": t, "achieved_gflops": flops / t / 1e9,
            "fraction_of_peak": flops / t / 1e9 / peak_gflops}


def composed_setup(overrides: list[str]):
    """``(cfg, robot, trajectory, controller, controller_info)`` as ``evaluate.py`` composes and builds them from
    the Hydra ``overrides`` of ``conf/evaluate.yaml`` (seeds derived as evaluate.py derives them, so a GP
    controller loads evaluate.py's cached checkpoint; no logger)."""
    from hydra import compose, initialize_config_dir

    from gpbal.config.schema import register_configs
    from gpbal.config.seeds import resolve_seeds
    from gpbal.pipeline.common import build, build_robot
    from gpbal.pipeline.controllers import build_controller

    torch.set_default_dtype(torch.float64)
    register_configs()
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose("evaluate", overrides=[*overrides, "logger=none"])
    resolve_seeds(cfg)
    robot = build_robot(cfg)
    controller, info = build_controller(cfg, robot)
    return cfg, robot, build(cfg.trajectory, "trajectory"), controller, info


def run_config(robot, model, B: int, settings: MPCSettings, steps: int, warmup: int, check_every: int,
               check_rows: int | None = None, flops_peak: float | None = None, traj=None,
               x0_std: list[float] | None = (0.05, 0.05, 0.03, 0.05), dt: float = 0.02) -> dict:
    """One closed loop of ``B`` robots for ``steps`` control steps on ``traj`` (default: the Furuta's composite
    sine), initial states spread by ``x0_std`` (default: the Furuta benchmark's; None: the robot's own)."""
    traj = CompositeSine() if traj is None else traj
    s0, _ = initial_states(robot, traj, x0_std, B, [0])
    controller = RecordingController(model, settings)
    t0 = time.perf_counter()
    res = simulate(robot, controller, traj, s0, duration=steps * dt, dt=dt, progress=False)
    wall = time.perf_counter() - t0
    solve_s = sorted(res.info["solve_time_s"][0, warmup:].tolist())
    evals = res.info["mpc_evaluations"][0, warmup:]
    rejected = res.info["mpc_rejected"][0, warmup:]
    solver = settings.solver
    row = {"B": B, "solver": type(solver).__name__, "max_iter": solver.max_iter, "compile": settings.execution.compile,
           "final_gradient": getattr(solver, "final_gradient", None),
           "trust_radius": getattr(solver, "trust_radius", None),
           "steps": steps, "warmup_steps_excluded": warmup,
           "first_step_s": float(res.info["solve_time_s"][0, 0]),
           "solve_ms_median": 1e3 * statistics.median(solve_s),
           "solve_ms_p95": 1e3 * solve_s[int(0.95 * (len(solve_s) - 1))],
           "evaluations_per_problem_mean": float(evals.mean()),
           "rejected_per_problem_mean": float(rejected.mean()),
           "closed_loop_wall_s": wall,
           "closed_loop_robot_steps_per_s": B * steps / wall,
           "failed": int(res.failed.sum())}
    if flops_peak is not None:
        row.update(solve_flops(controller, flops_peak))
    if B <= 4:  # a small batch costs its number of operations: count them (a separate, untimed loop)
        row.update(solve_operations(robot, model, settings, B, traj, x0_std, dt))
    if check_every > 0:
        row.update(converged_cost_ratio(controller, check_every, warmup, check_rows))
        row["check_rows"] = check_rows or B
    return row


def main() -> None:
    argv = sys.argv[1:]
    overrides: list[str] | None = None
    if "--config" in argv:  # Hydra overrides up to "--", then this script's own options
        i = argv.index("--config")
        j = argv.index("--", i) if "--" in argv[i:] else len(argv)
        overrides, argv = argv[i + 1 : j], argv[:i] + argv[j + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 1024])
    parser.add_argument("--n-train", type=int, default=800)
    parser.add_argument("--solver", nargs="+", default=["gauss_newton"], choices=["gauss_newton", "lbfgs"])
    parser.add_argument("--variance", nargs="+", default=["lowrank"], choices=["exact", "lowrank"])
    parser.add_argument("--max-iter", type=int, nargs="+", default=[3])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=10, help="first steps left out of the latency statistics")
    parser.add_argument("--check-every", type=int, default=10, help="re-solve every k-th problem to convergence")
    parser.add_argument("--check-rows", type=int, default=0,
                        help="B > 64: check the first K robots of every --check-every-th step (0: no check)")
    parser.add_argument("--compile", action="store_true", help="torch.compile the cost (fixed shapes)")
    parser.add_argument("--no-final-gradient", action="store_true",  # with --config: the config's setting otherwise
                        help="Gauss-Newton: skip the diagnostic gradient after the last iteration")
    parser.add_argument("--trust-radius", type=float, default=None,
                        help="Gauss-Newton trust radius (0: off; default: the configured one)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="a Furuta gp.ckpt (train.py / evaluate.py's cache): benchmark the GPs evaluate.py runs, "
                             "with their fitted hyper-parameters, instead of the fixed-hyper-parameter pool GPs")
    parser.add_argument("--no-retain-memory", action="store_true",
                        help="leave glibc's allocator as it is (evaluate.py: eval.retain_memory=false)")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(args.threads)
    retained = False if args.no_retain_memory else retain_freed_memory()
    out = {"benchmark": "control_latency", "cpu_model": cpu_model(), "cpu_count": os.cpu_count(),
           "torch_threads": torch.get_num_threads(), "retain_memory": retained, "torch": torch.__version__,
           "n_train": args.n_train,
           "load_average_start": load_average(), **git_state(), "results": []}
    if overrides is not None:
        run_composed(args, overrides, out)
        return
    robot = Furuta()
    if args.checkpoint is not None and not args.checkpoint.is_file():
        parser.error(f"--checkpoint {args.checkpoint} is not a file")
    out["gps"] = str(args.checkpoint) if args.checkpoint else f"fixed hyper-parameters, N = {args.n_train} pool points"
    # the fp64 GEMM peak at this thread count, measured in this run (every row; B >= 256 rows report a fraction)
    out["peak"] = machine_peaks((args.threads,))
    peak = out["peak"][f"float64_t{args.threads}"]["gflops_median"]
    out["dispatch_overhead"] = {"start": dispatch_overhead()}
    for variance in args.variance:
        if args.checkpoint is not None:
            from gpbal.pipeline.controllers import load_control_model

            model, info = load_control_model(str(args.checkpoint), robot, variance)
            out.setdefault("lowrank", {})[variance] = info.get("lowrank")
            out["n_train"] = info["n_train"]
        else:
            model = build_model(robot, args.n_train, variance)
        for solver in args.solver:
            for max_iter in args.max_iter:
                # the library's autograd-gradient Gauss-Newton: these GPs are not a robot's configured controller
                final = not args.no_final_gradient
                chosen = (LBFGS(max_iter=max_iter) if solver == "lbfgs" else
                          GaussNewton(max_iter=max_iter, gradient="autograd", final_gradient=final))
                settings = MPCSettings(solver=chosen, execution=ExecutionSettings(compile=args.compile))
                for B in args.batches:
                    rows = None if B <= 64 else args.check_rows
                    every = args.check_every if B <= 64 or rows else 0
                    row = {"variance": variance, **run_config(robot, model, B, settings, args.steps, args.warmup,
                                                              every, rows, peak if B >= 256 else None)}
                    out["results"].append(row)
                    print(json.dumps(row), flush=True, file=sys.stderr)
    out["load_average_end"] = load_average()
    out["dispatch_overhead"]["end"] = dispatch_overhead()
    emit(out, args.out)


def with_execution(settings: MPCSettings, **kw) -> MPCSettings:
    """``settings`` with the execution settings ``kw`` replaced."""
    return replace(settings, execution=replace(settings.execution, **kw))


def solver_from(configured, name: str, max_iter: int, args: argparse.Namespace):
    """The solver ``name`` with ``max_iter`` iterations: the configured one's other settings when it is that
    solver (``--no-final-gradient`` and ``--trust-radius`` replace its own), else the solver's defaults."""
    if name == "lbfgs":
        return replace(configured, max_iter=max_iter) if isinstance(configured, LBFGS) else LBFGS(max_iter=max_iter)
    gn = configured if isinstance(configured, GaussNewton) else GaussNewton()
    return replace(gn, max_iter=max_iter, final_gradient=gn.final_gradient and not args.no_final_gradient,
                   trust_radius=gn.trust_radius if args.trust_radius is None else args.trust_radius)


def run_composed(args: argparse.Namespace, overrides: list[str], out: dict) -> None:
    """The benchmark on the robot, reference, model and MPC settings of the Hydra ``overrides``."""
    cfg, robot, traj, built, info = composed_setup(overrides)
    out.update({"overrides": overrides, "robot": robot.name, "trajectory": type(traj).__name__,
                "controller_info": info, "n_train": info.get("n_train")})
    # the same-run fp64 GEMM peak (median of 7 samples; it moves ~30 % between runs): B >= 256 rows are read
    # against it, and every row can be compared across hosts through it
    out["peak"] = machine_peaks((args.threads,))
    peak = out.get("peak", {}).get(f"float64_t{args.threads}", {}).get("gflops_median")
    # B = 1 rows cost their number of tensor operations: read them against the time of one, before and after
    out["dispatch_overhead"] = {"start": dispatch_overhead()}
    for solver in args.solver:
        for max_iter in args.max_iter:
            settings = with_execution(replace(built.settings, solver=solver_from(built.settings.solver, solver,
                                                                                   max_iter, args)),
                                      compile=args.compile)
            for B in args.batches:
                rows = None if B <= 64 else args.check_rows
                every = args.check_every if B <= 64 or rows else 0
                row = run_config(robot, built.model, B, settings, args.steps, args.warmup, every, rows,
                                 peak if B >= 256 else None, traj=traj, x0_std=cfg.robot.x0_std, dt=cfg.sim.dt)
                out["results"].append(row)
                print(json.dumps(row), flush=True, file=sys.stderr)
    out["load_average_end"] = load_average()
    out["dispatch_overhead"]["end"] = dispatch_overhead()
    emit(out, args.out)


if __name__ == "__main__":
    main()
