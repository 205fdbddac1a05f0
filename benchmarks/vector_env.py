"""Throughput of the batched Gymnasium vector env: ``B`` robots stepped in one tensor.

    python benchmarks/vector_env.py --num-envs 1024 --steps 200 --threads 1

Prints JSON: robot-steps per second (median over repeats of ``--steps`` random-action steps, each step one
control period of 20 ms = 20 RK4 sub-steps), with the CPU model, torch threads and the load average before
and after (other jobs may share the cores).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
import torch
from flops import load_average

from gpbal.provenance import cpu_model


def bench(env_id: str, num_envs: int, steps: int, repeats: int) -> dict:
    """Median seconds per vector step of ``env_id`` at ``num_envs`` copies, random actions."""
    import gymnasium as gym

    import gpbal.envs  # noqa: F401  (registers the ids)

    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [0.2 * envs.action_space.sample() for _ in range(steps)]  # small inputs: most robots stay up
    envs.step(actions[0])  # warm-up
    times, ended = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = envs.step(a)
            ended += int(term.sum() + trunc.sum())
        times.append((time.perf_counter() - t0) / steps)
    s = statistics.median(times)
    return {"env": env_id, "num_envs": num_envs, "steps": steps, "repeats": repeats, "seconds_per_step": s,
            "robot_steps_per_s": num_envs / s, "episodes_ended": ended,
            "seconds_per_step_all": [round(t, 6) for t in times]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=200, help="vector steps per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--envs", nargs="+", default=["gpbal/Furuta-v0", "gpbal/Bikebot-v0", "gpbal/CartPole-v0"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load_before = load_average()
    rows = [bench(e, args.num_envs, args.steps, args.repeats) for e in args.envs]
    print(json.dumps({
        "benchmark": "vector_env",
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "load_average_before": load_before,
        "load_average_after": load_average(),
        "results": rows,
    }, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
