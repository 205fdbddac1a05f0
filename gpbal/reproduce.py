"""``gpbal-reproduce``: the paper's tables and figures at this commit, by one command.

Runs Table I (``experiment=table1``, Furuta), Table II (``table2``, bikebot), Fig. 10(a) (``fig10a``, with the
EIC's point beside it) and Fig. 10(b) (``fig10b``) as the Hydra sweeps they are, each into
``<out>/<experiment>``, then :func:`gpbal.compare.compare` on each, and writes ``<out>/REPRODUCE.md``: every
generated table under the commit, date and command that produced it. A sweep point that already finished with
the same config is skipped (:mod:`gpbal.pipeline.resume`), so an interrupted run resumes where it stopped::

    gpbal-reproduce --out repro                      # the full run (hours: 8 draws x 6 N x 2 arms for fig10a)
    gpbal-reproduce --quick --out repro-quick        # a few runs per cell, 2 draws, short closed loops
    gpbal-reproduce --only table1 fig10a --launcher joblib --n-jobs 2

``--quick`` keeps each experiment's structure and cuts its size: 2 runs per cell of one seed, Table I / II on
their first trajectory without the vendor gap (the oracle eager, not compiled), fig10a on 2 draws x N = 50,
200 (fitted arm), fig10b on nu = 0, 1e4 (step horizon), closed loops of 2 s. Its numbers are a smoke test of
the pipeline, not results.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field

from gpbal.provenance import code_commit, host

__all__ = ["EXPERIMENTS", "Step", "plan", "main"]


@dataclass(frozen=True)
class Step:
    """One ``gpbal-evaluate`` invocation: a sweep (``multirun``) or a single run into ``subdir``."""

    experiment: str
    overrides: tuple[str, ...]
    multirun: bool = True
    subdir: str | None = None


@dataclass(frozen=True)
class Experiment:
    name: str
    full: tuple[Step, ...]
    quick: tuple[Step, ...]
    compare_args: tuple[str, ...] = field(default_factory=tuple)


_Q = ("eval.n_runs=2", "eval.seeds=[0]")
# The quick tables run the oracle eager: its compiled cost (conf/controller/oracle.yaml) pays back over 96
# x 10 s runs, not over 2 x 2 s, and compiling it took 16.6 of the quick Table I's 17.8 min and 7.7 of Table
# II's 10.2 (load 4-6 on 2 cores).
_EAGER_ORACLE = ("controller=oracle", "controller.mpc.execution.compile=false")


def _quick_table(experiment: str, *cell: str) -> tuple[Step, ...]:
    return (Step(experiment, (*_Q, "eval.duration=2.0", *cell, "controller=eic,gpmpc")),
            Step(experiment, (*_Q, "eval.duration=2.0", *cell, *_EAGER_ORACLE)))


EXPERIMENTS: dict[str, Experiment] = {
    "table1": Experiment(
        "table1", (Step("table1", ()),),
        _quick_table("table1", "robot.mismatch=none", "trajectory=composite_sine")),
    "table2": Experiment(
        "table2", (Step("table2", ()),),
        _quick_table("table2", "robot.mismatch=none", "trajectory=straight")),
    "fig10a": Experiment(
        "fig10a",
        (Step("fig10a", ()), Step("fig10a", ("controller=eic",), multirun=False, subdir="eic")),
        (Step("fig10a", (*_Q, "eval.duration=2.0", "gp.hypers=fit", "data.split_seed=0,1",
                         "data.n_train=50,200")),
         Step("fig10a", (*_Q, "eval.duration=2.0", "controller=eic"), multirun=False, subdir="eic"))),
    "fig10b": Experiment(
        "fig10b", (Step("fig10b", ()),),
        (Step("fig10b", (*_Q, "eval.duration=2.0", "controller.mpc.nu_horizon=step",
                         "controller.mpc.nu=0.0,1.0e4")),)),
}


#: the module each launcher's Hydra plugin installs (checked before any sweep starts)
_PLUGINS = {"joblib": "hydra_plugins.hydra_joblib_launcher",
            "submitit_local": "hydra_plugins.hydra_submitit_launcher"}


def plan(names: list[str], quick: bool, out: str, launcher: str, n_jobs: int) -> list[tuple[str, list[str]]]:
    """``[(experiment, argv of gpbal-evaluate)]`` in order, each writing under ``<out>/<experiment>``."""
    steps = []
    for name in names:
        exp = EXPERIMENTS[name]
        root = os.path.join(out, name)
        for s in exp.quick if quick else exp.full:
            # paths.* stay at their defaults: each command runs in ``out``, so the GP cache is ``out/outputs/cache``
            argv = [f"experiment={s.experiment}", *s.overrides, "logger=none", "eval.progress=false",
                    "gp.fit.progress_bar=false"]
            if s.multirun:
                argv = ["-m", *argv, f"hydra.sweep.dir={root}"]
                if launcher != "basic":
                    argv += [f"hydra/launcher={launcher}", f"hydra.launcher.n_jobs={n_jobs}"]
            else:
                argv.append(f"hydra.run.dir={os.path.join(root, s.subdir or 'run')}")
            steps.append((name, argv))
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="reproduce", help="output directory (default ./reproduce)")
    parser.add_argument("--quick", action="store_true", help="a few runs per cell, 2 draws: a pipeline check")
    parser.add_argument("--only", nargs="+", choices=list(EXPERIMENTS), default=list(EXPERIMENTS))
    parser.add_argument("--launcher", default="basic", choices=["basic", "joblib", "submitit_local"],
                        help="Hydra launcher of the sweeps (default basic: one point at a time)")
    parser.add_argument("--n-jobs", type=int, default=2, help="parallel points (joblib / submitit)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    parser.add_argument("--publish", action="store_true",
                        help="then write the tables into README.md and docs/results.md (gpbal.publish; not --quick)")
    parser.add_argument("--readme", help="the README to publish into (default: this checkout's README.md)")
    parser.add_argument("--results", help="the results document (default: this checkout's docs/results.md)")
    args = parser.parse_args(argv)
    if args.n_jobs < 1:
        parser.error(f"--n-jobs must be >= 1, got {args.n_jobs}")
    if args.launcher != "basic" and not args.dry_run and importlib.util.find_spec(_PLUGINS[args.launcher]) is None:
        parser.error(f"--launcher {args.launcher} needs Hydra's {args.launcher} launcher plugin, which is not "
                     "installed: pip install 'gpbal[sweeps]' (or run with the default --launcher basic)")
    if args.publish and args.quick:
        parser.error("--publish writes results into the docs; a --quick run is a pipeline check, not results")
    out = os.path.abspath(args.out)
    steps = plan(args.only, args.quick, out, args.launcher, args.n_jobs)
    evaluate = [sys.executable, "-c", "from gpbal.cli import evaluate; evaluate()"]
    os.environ["PYTHONPATH"] = os.pathsep.join(  # the subprocesses import this gpbal, from whatever directory
        [os.path.dirname(os.path.dirname(os.path.abspath(__file__))), *filter(None, [os.environ.get("PYTHONPATH")])])
    if args.dry_run:
        for _, a in steps:
            print("gpbal-evaluate " + shlex.join(a))
        return 0
    os.makedirs(out, exist_ok=True)
    commit, started, machine = code_commit(), dt.datetime.now(dt.timezone.utc), host()
    walls: dict[str, float] = {}
    for name, a in steps:
        print(f"[reproduce] {name}: gpbal-evaluate {shlex.join(a)}", flush=True)
        t0 = time.perf_counter()
        if subprocess.run([*evaluate, *a], cwd=out).returncode != 0:
            print(f"[reproduce] {name} failed; re-run the same command to resume", file=sys.stderr)
            return 1
        walls[name] = walls.get(name, 0.0) + time.perf_counter() - t0
    from gpbal.compare import compare
    from gpbal.io import atomic_write, write_json

    mode = "quick (a pipeline check, not results)" if args.quick else "full"
    cmd = "gpbal-reproduce " + shlex.join(argv if argv is not None else sys.argv[1:])
    previous = _previous(out, args.quick)
    report = [f"# Reproduced at {commit}, {started:%Y-%m-%d %H:%M} UTC ({mode})", "", f"Command: `{cmd}`", ""]
    experiments = dict(previous.get("experiments", {}))
    for name in args.only:
        root = os.path.join(out, name)
        md = compare(root, figures=True, n_boot=500 if args.quick else 2000)
        # a resumed sweep adds this invocation's time to the time its finished points took before
        wall = walls.get(name, 0.0) / 60 + experiments.get(name, {}).get("wall_min", 0.0)
        experiments[name] = {"sweep": root, "wall_min": wall, "markdown": md}
        report += [f"## {name} ({wall:.1f} min)", "", f"Sweep directory: `{name}/` (in the output directory)", "",
                   md, ""]
    report.append(f"Total wall time: {sum(walls.values()) / 60:.1f} min.")
    text = "\n".join(report) + "\n"
    atomic_write(os.path.join(out, "REPRODUCE.md"), lambda fh: fh.write(text.encode()))
    write_json(os.path.join(out, "reproduce.json"),
               {"commit": commit, "started": f"{started:%Y-%m-%d %H:%M}", "command": cmd, "quick": args.quick,
                "host": {**machine, "load_1min_at_end": host()["load_1min"]}, "experiments": experiments})
    print(text)
    if args.publish:
        from gpbal.publish import main as publish

        return publish([out, *(["--readme", args.readme] if args.readme else []),
                        *(["--results", args.results] if args.results else [])])
    return 0


def _previous(out: str, quick: bool) -> dict:
    """The last ``reproduce.json`` in ``out`` if it is of the same mode (its experiments' wall times carry over
    to a resumed run), else ``{}``."""
    path = os.path.join(out, "reproduce.json")
    try:
        with open(path) as fh:
            old = json.load(fh)
    except (OSError, ValueError):
        return {}
    return old if bool(old.get("quick")) == quick else {}

if __name__ == "__main__":
    sys.exit(main())
