"""MPC solve time per control step and closed-loop throughput; prints one JSON object.

    python benchmarks/mpc_solve.py                       # B = 1, 16, 256, 1024; N = 200, 800
    python benchmarks/mpc_solve.py --batches 1 16 --n-train 800 --max-iter 30 --repeats 5

The GPs are built on a real Furuta open-loop pool with fixed hyper-parameters (the timing does not depend on
their values); the MPC is the default `controller=gpmpc` problem (H = 27, exact variance, covariance
propagation, nu-term). Each solve starts from a zero warm start, so iterations are an upper bound of what a
shifted warm start needs in closed loop.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from gpbal.control.learning import LearningController
from gpbal.control.models import GPControlModel
from gpbal.control.mpc import GPMPC, MPCSettings
from gpbal.data.collect import OpenLoopCollector
from gpbal.gp import TrainedGP
from gpbal.robots.furuta import Furuta
from gpbal.sim.engine import simulate
from gpbal.sim.initial import initial_states
from gpbal.trajectories import CompositeSine

INPUTS = ["theta_dot", "alpha", "alpha_dot", "alpha_ddot"]


def build_model(robot: Furuta, n_train: int) -> GPControlModel:
    pool = OpenLoopCollector(n_swings=120).collect(robot, seed=0, progress=False)
    train, _ = pool.split(n_train, 50, seed=0)
    x = train.columns(INPUTS)
    ls = x.std(0)
    gp_t = TrainedGP.from_hyperparameters(x, train.y_theta, INPUTS, ["theta_ddot"], ls, train.y_theta.var(), 1.0)
    gp_a = TrainedGP.from_hyperparameters(x, train.y_alpha, INPUTS, ["kappa_alpha"], ls, train.y_alpha.var(), 0.01)
    return GPControlModel(gp_t.predictor(), gp_a.predictor(), pool.x_names, 1, 1)


def time_solve(model: GPControlModel, B: int, settings: MPCSettings, repeats: int) -> dict:
    mpc = GPMPC(model, settings, 0.02)
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(0)
    theta = 0.05 * torch.randn(B, 2, generator=g)
    alpha = 0.02 * torch.randn(B, 2, generator=g)
    t = torch.arange(settings.horizon + 2) * 0.02
    ref = CompositeSine()(t.expand(B, -1))
    ref_theta = torch.cat([ref.pos, ref.vel], dim=-1)
    dec0 = torch.zeros(B, settings.horizon + 1, 1)
    times, iters = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan = mpc.solve(theta, alpha, alpha, ref_theta, dec0)
        times.append(time.perf_counter() - t0)
        iters.append(float(plan.result.iterations.float().mean()))
    return {"B": B, "solve_ms_median": 1e3 * statistics.median(times), "solve_ms_per_problem":
            1e3 * statistics.median(times) / B, "iterations_mean": statistics.mean(iters),
            "converged_fraction": float(plan.result.converged.float().mean())}


def closed_loop_rate(robot: Furuta, model: GPControlModel, B: int, settings: MPCSettings, steps: int) -> float:
    traj = CompositeSine()
    s0, _ = initial_states(robot, traj, [0.05, 0.05, 0.03, 0.05], B, [0])
    t0 = time.perf_counter()
    simulate(robot, LearningController(model, settings), traj, s0, duration=steps * 0.02, progress=False)
    return B * steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 256, 1024])
    parser.add_argument("--n-train", type=int, nargs="+", default=[200, 800])
    parser.add_argument("--max-iter", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--closed-loop-steps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(args.threads)
    robot = Furuta()
    settings = MPCSettings(max_iter=args.max_iter)
    out = {"benchmark": "mpc_solve", "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
           "torch": torch.__version__, "horizon": settings.horizon, "max_iter": args.max_iter, "results": []}
    for n in args.n_train:
        model = build_model(robot, n)
        for B in args.batches:
            row = {"N": n, **time_solve(model, B, settings, args.repeats if B <= 256 else 1)}
            row["closed_loop_robot_steps_per_s"] = closed_loop_rate(robot, model, B, settings,
                                                                    args.closed_loop_steps)
            out["results"].append(row)
            print(json.dumps(row), flush=True, file=__import__("sys").stderr)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
