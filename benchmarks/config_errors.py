"""Time to the first error of config value mistakes: each case runs ``python evaluate.py`` (or ``train.py``)
of a source tree as a user would, and the wall time to the process's exit and the first ``error:`` line it
printed are recorded, with the process's CPU seconds (its wall time on an idle core; the wall time grows
with the machine's load). JSON on stdout.

    python benchmarks/config_errors.py [--root TREE] [--repeat 1]

``--root`` runs another checkout's scripts (e.g. the commit before a change) for a before / after table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time

#: (script, overrides): value mistakes whose checks live in the library (robot, trajectory, MPC, sensor, gap,
#: collector, input files)
CASES = [
    ("evaluate.py", ["+robot.params.m_p=-1"]),
    ("evaluate.py", ["+robot.params.l_pp=0.3"]),
    ("evaluate.py", ["robot.mismatch=bogus"]),
    ("train.py", ["robot.mismatch=bogus"]),
    ("evaluate.py", ["robot.x0_std=[0.1,0.1]"]),
    ("evaluate.py", ["robot=bikebot", "robot.x0_std=[0,0,0,0]"]),
    ("evaluate.py", ["trajectory=circle"]),
    ("evaluate.py", ["robot=bikebot", "trajectory=composite_sine"]),
    ("evaluate.py", ["controller=gpmpc", "controller.mpc.horizon=0"]),
    ("evaluate.py", ["controller=gpmpc", "controller.mpc.nu=-1"]),
    ("evaluate.py", ["controller=gpmpc", "+robot.mpc.solver.gradient=newton"]),  # the robot solver node omits it
    ("evaluate.py", ["controller=gpmpc", "robot.mpc.solver.max_iter=0"]),
    ("evaluate.py", ["robot.mismatch=vendor_gap", "robot.gap=1e9"]),
    ("evaluate.py", ["robot.gap=0.5"]),
    ("evaluate.py", ["+robot.plant.delay_s=1000"]),
    ("evaluate.py", ["+robot.plant.bogus=1"]),
    ("evaluate.py", ["sim=hardware", "sim.encoder.noise_std=[1e6,1e6]"]),
    ("evaluate.py", ["sim=hardware", "sim.encoder.noise_std=[0.1]"]),
    ("evaluate.py", ["controller=gpmpc", "controller.mpc.q1=[1.0]"]),
    ("evaluate.py", ["gp.frame=heading"]),
    ("train.py", ["robot=bikebot", "data.collector.speed=-2"]),
    # the collector against the robot, the input files and the GP columns
    ("train.py", ["robot=bikebot", "data.collector.x0_std=[0.1]"]),
    ("train.py", ["robot=bikebot", "data.collector.dither_amplitudes=[[0.1]]",
                  "data.collector.dither_frequencies=[[1.0]]"]),
    ("train.py", ["+data.collector.position_noise_std=[0.1]"]),
    ("train.py", ["data.path=/nonexistent/dataset.npz"]),
    ("evaluate.py", ["controller=gpmpc", "checkpoint=/nonexistent/gp.ckpt"]),
    ("evaluate.py", ["controller=gpmpc", "robot.gp_inputs=[bogus]"]),
]


def run_case(root: str, script: str, overrides: list[str], run_dir: str) -> dict:
    env = {**os.environ, "PYTHONPATH": root, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline",
           "WANDB_SILENT": "true", "MPLBACKEND": "Agg"}
    cmd = [sys.executable, os.path.join(root, script), *overrides, "logger=none", f"hydra.run.dir={run_dir}",
           f"paths.root_dir={run_dir}"]
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=run_dir, timeout=900)
    wall, c1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU seconds of the process: what its wall time is on an idle core (wall grows with the machine's load)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    first = next((ln for ln in lines if ln.startswith("error:")), None)
    if first is None:  # a traceback: its last line is what names the problem
        first = lines[-1] if lines else ""
    return {"command": f"{script} {' '.join(overrides)}", "rc": out.returncode, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2),
            "first_line": first[:240]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    rows, load_start = [], os.getloadavg()[0]
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    with tempfile.TemporaryDirectory() as tmp:
        for i, (script, overrides) in enumerate(CASES):
            runs = []
            for r in range(args.repeat):
                os.makedirs(os.path.join(tmp, f"{i}-{r}"))
                runs.append(run_case(os.path.abspath(args.root), script, overrides, os.path.join(tmp, f"{i}-{r}")))
            row = min(runs, key=lambda x: x["wall_s"])
            rows.append(row)
    walls = [r["wall_s"] for r in rows]
    cpus = [r["cpu_s"] for r in rows]
    commit = subprocess.run(["git", "-C", args.root, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    print(json.dumps({"root": args.root, "commit": commit, "date_utc": started, "host": platform.node(),
                      "cpus": os.cpu_count(), "load_1min_at_start": load_start, "load_1min_at_end": os.getloadavg()[0],
                      "over_3s": sum(w > 3 for w in walls), "median_s": statistics.median(walls),
                      "max_s": max(walls), "median_cpu_s": statistics.median(cpus), "max_cpu_s": max(cpus),
                      "cases": rows}, indent=1))


if __name__ == "__main__":
    main()
