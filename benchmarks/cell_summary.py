"""One JSON for finished ``evaluate.py`` cells: metrics, falls, MPC diagnostics and wall / CPU time, with the
host's provenance (CPU model, torch threads, load average and the fp64 GEMM peak measured when the summary is
written, for reading wall times from a shared host).

    /usr/bin/time -f "%e %U %S" -o time.txt python evaluate.py robot=bikebot ... hydra.run.dir=outputs/t2/circle
    python benchmarks/cell_summary.py outputs/t2/circle:time.txt outputs/t2/straight:time2.txt \
        --out benchmarks/results/table2_bikebot_gp.json

Each argument is ``RUN_DIR[:TIME_FILE]``; ``TIME_FILE`` holds the process's wall, user and system seconds (as
``/usr/bin/time -f "%e s wall total, %U s user, %S s sys"`` or ``"%e %U %S"`` writes them), everything
included: GP load, compile, closed loop. The command is read back from the run's ``.hydra/overrides.yaml``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import torch

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
from flops import load_average, machine_peaks  # noqa: E402
from mpc_solve import emit, git_state  # noqa: E402

from gpbal.provenance import cpu_model  # noqa: E402


def process_times(path: Path) -> dict:
    """``{"wall_s", "user_s", "sys_s"}`` from the last line of ``/usr/bin/time`` output holding three numbers."""
    for line in reversed(path.read_text().splitlines()):
        vals = [float(v) for v in re.findall(r"\d+\.\d+", line)][:3]
        if len(vals) == 3:
            return {"wall_s": vals[0], "user_s": vals[1], "sys_s": vals[2]}
    raise ValueError(f"{path}: no line with wall, user and system seconds")


def _eval_threads(run_dir: Path) -> int | None:
    """``eval.threads`` of the run (the torch thread count evaluate.py set)."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    return OmegaConf.select(cfg, "eval.threads")


def cell(run_dir: Path, time_file: Path | None) -> dict:
    """Summary of one finished run directory."""
    res = json.loads((run_dir / "results.json").read_text())
    overrides = (run_dir / ".hydra" / "overrides.yaml").read_text().split("\n")
    row = {"run_dir": str(run_dir), "command": "python evaluate.py " + " ".join(
               o[2:].strip() for o in overrides if o.startswith("- ")),
           "robot": res["robot"], "controller": res["controller"], "trajectory": res["trajectory"],
           "mismatch": res["mismatch"], "n_runs": res["n_runs"], "n_failed": res["n_failed"],
           "failures": res["failures"], "duration_s": res["duration_s"],
           "metrics": {k: v for k, v in res["metrics"].items() if k.startswith(("rmse", "steady_rmse"))},
           "closed_loop": res["timing"], "mpc": res.get("mpc", {}),
           "controller_mpc": res["controller_info"].get("mpc"),
           "torch_threads": _eval_threads(run_dir)}
    if time_file is not None:
        row["process"] = process_times(time_file)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="RUN_DIR[:TIME_FILE]")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--note", action="append", default=[],
                        help="a line of context for the JSON (the code a run used, its environment), repeatable")
    args = parser.parse_args()
    out = {"benchmark": "cell_summary", "cpu_model": cpu_model(), "torch": torch.__version__,
           "load_average_at_summary": load_average(), **git_state(), "notes": args.note, "cells": []}
    for spec in args.runs:
        run_dir, _, time_file = spec.partition(":")
        out["cells"].append(cell(Path(run_dir), Path(time_file) if time_file else None))
    out["peak_at_summary"] = machine_peaks((args.threads,))
    emit(out, args.out)


if __name__ == "__main__":
    main()
