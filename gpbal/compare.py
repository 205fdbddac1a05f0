"""Turn a sweep directory into the paper's tables: ``python -m gpbal.compare multirun/table1/<time>``.

Reads every ``results.json`` below the directory, groups runs by (robot, mismatch, trajectory), and writes
``table.md`` and ``table.csv`` beside them: mean ± std across runs of the tracking and balance RMSEs, the
same errors in the paper's statistic ("pooled": RMS ± std of |e(t)| over time and runs), falls, the ratio
to the EIC baseline of the same group evaluated on the same settings, and the paper's own (hardware)
numbers. A truncated or foreign ``results.json`` is named, left out, and listed in the table's notes.

A sweep whose GP points differ in the training-set size N and/or the variance weight nu (``experiment=fig10a``,
``fig10b``, ``theorem1``; or any directory with ``--theorem1``) also gets the Theorem 1 / Fig. 10 analysis of
:mod:`gpbal.analysis`: ``theorem1.md``, ``theorem1.csv``, ``theorem1.json`` and contour / bound figures.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys

from gpbal.io import atomic_write, disk_error_line
from gpbal.paper import PAPER

TRAJ_KEYS = {"CompositeSine": "composite_sine", "SquareWave": "square_wave", "StraightLine": "straight",
             "Sinusoid": "sinusoid", "Circle": "circle"}
METRICS = {"furuta": ("rmse_theta_deg", "rmse_alpha_deg"), "bikebot": ("rmse_position_m", "rmse_roll_deg")}


def metric_keys(robot: str, metrics: dict) -> tuple[str, str]:
    """The (tracking, balance) metric names of a robot's table: the paper robots' own, else the first two RMSE
    entries of its ``metrics`` (the pipeline writes the robot's ``theta_metric`` and ``alpha_metric`` first),
    padded with ``"-"`` when a foreign result has fewer."""
    if robot in METRICS:
        return METRICS[robot]
    keys = [k for k in metrics if k.startswith("rmse_") and not k.startswith("rmse_steady")] or list(metrics)
    keys = [*keys[:2], "-", "-"][:2]
    return keys[0], keys[1]


#: what a results.json of this package always holds; a file without these keys is not one of ours
REQUIRED_KEYS = ("robot", "controller", "trajectory", "n_runs", "n_failed", "metrics", "per_run")


#: the type each required entry of a results.json has
REQUIRED_TYPES = {"robot": str, "controller": str, "trajectory": str, "n_runs": int, "n_failed": int,
                  "metrics": dict, "per_run": dict}


def malformed(res: dict) -> str | None:
    """What is wrong with the types of a results file's entries (``None``: nothing)."""
    for key, kind in REQUIRED_TYPES.items():
        value = res[key]
        if not isinstance(value, kind) or isinstance(value, bool):
            return f"{key} is a {type(value).__name__}, not a {kind.__name__}"
    for name, stats in res["metrics"].items():
        if not isinstance(stats, dict) or not all(v is None or (isinstance(v, (int, float)) and not
                                                               isinstance(v, bool)) for v in stats.values()):
            return f"metrics.{name} is not a mapping of numbers"
    for key in ("mismatch",):
        if key in res and not isinstance(res[key], str):
            return f"{key} is a {type(res[key]).__name__}, not a str"
    return None


def load_results(root: str, skipped: list[str] | None = None) -> list[dict]:
    """All readable ``results.json`` under ``root`` (each with its directory as ``_dir``).

    A truncated or foreign file is left out and named in ``skipped`` (when given), so one bad point never
    hides the others. Raises ``ValueError`` when ``root`` does not exist or holds no readable result.
    """
    if not os.path.isdir(root):
        raise ValueError(f"{root} does not exist or is not a directory")
    rows, bad = [], []
    for dirpath, dirnames, files in os.walk(root):
        dirnames.sort()
        if "results.json" not in files:
            continue
        path = os.path.join(dirpath, "results.json")
        rel = os.path.relpath(path, root)
        try:
            with open(path) as fh:
                res = json.load(fh)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            bad.append(f"{rel}: skipped, not readable JSON ({err})")
            continue
        missing = [k for k in REQUIRED_KEYS if not isinstance(res, dict) or k not in res]
        if missing:
            bad.append(f"{rel}: skipped, not a gpbal results file (no {', '.join(missing)})")
            continue
        wrong = malformed(res)
        if wrong:
            bad.append(f"{rel}: skipped, not a gpbal results file ({wrong})")
            continue
        res["_dir"] = os.path.relpath(dirpath, root)
        rows.append(res)
    for note in bad:
        print(f"warning: {note}", file=sys.stderr)
    if skipped is not None:
        skipped.extend(bad)
    if not rows:
        raise ValueError(f"no readable results.json found under {root}" + (f" ({len(bad)} skipped)" if bad else ""))
    return rows


def scenario(root: str, res: dict) -> dict:
    """What a point was evaluated on, apart from the controller: the keys an EIC reference must share with
    the point it is compared to (from ``results.json`` and the point's stored config)."""
    from gpbal.analysis.sweep import point_config

    out = {k: res.get(k) for k in ("duration_s", "dt", "steady_fraction", "n_runs")}
    out["eval_seeds"] = (res.get("seeds") or {}).get("eval")
    try:
        cfg = point_config(os.path.join(root, res["_dir"]))
    except Exception as err:  # a truncated or foreign YAML file (omegaconf / yaml raise many kinds)
        print(f"warning: {res['_dir']}: its stored config is not readable ({str(err).splitlines()[0]}); the "
              "EIC reference is matched on results.json alone", file=sys.stderr)
        cfg = None
    if cfg is not None:
        from omegaconf import OmegaConf

        for key in ("trajectory", "sim", "robot.x0_std", "robot.params", "eval.seeds"):
            node = OmegaConf.select(cfg, key, default=None)
            out[key] = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
    return out


def eic_reference(root: str, r: dict, candidates: list[dict], notes: list[str]) -> dict | None:
    """The EIC point of the same (robot, mismatch, trajectory) group evaluated on the same scenario as ``r``;
    None (with a note listing the candidates) when none or several match."""
    if not candidates:
        return None
    want = scenario(root, r)
    same = [c for c in candidates
            if all(want[k] == v for k, v in scenario(root, c).items() if k in want and v is not None
                   and want[k] is not None)]
    if len(same) == 1:
        return same[0]
    names = ", ".join(c["_dir"] for c in (same or candidates))
    notes.append(f"{r['_dir']}: no × EIC ratio: {'several' if same else 'no'} EIC point(s) of its group "
                 f"match its evaluation settings (candidates: {names})")
    return None


# keys the table shows as columns already, and keys that say how a point ran, not what it is
_NOT_A_POINT = {"controller", "robot.mismatch", "trajectory", "experiment", "logger", "eval.progress",
                "gp.fit.progress_bar", "hydra.launcher.n_jobs"}


def _overrides(root: str, res: dict) -> dict[str, str]:
    """``{key: value}`` of the point's command-line and sweep overrides (Hydra's ``.hydra/overrides.yaml``;
    empty without it)."""
    import yaml

    path = os.path.join(root, res["_dir"], ".hydra", "overrides.yaml")
    try:
        with open(path) as fh:
            items = yaml.safe_load(fh) or []
    except (OSError, yaml.YAMLError):
        return {}
    pairs = (str(i).split("=", 1) for i in items if isinstance(i, str) and "=" in i)
    return {k.lstrip("+~"): v for k, v in pairs}


def point_labels(root: str, results: list[dict]) -> dict[str, str]:
    """``{result dir: "k=v k=v"}``: the overrides whose values differ between the results of one controller in
    one (robot, mismatch, trajectory) group (what a sweep varied beyond the table's columns: N, the draw, the
    fit, nu), so its rows are told apart; ``""`` for a controller with one row in its group."""
    groups: dict[tuple, dict[str, dict[str, str]]] = {}
    for r in results:
        key = (r["robot"], r.get("mismatch"), r["trajectory"], r["controller"])
        groups.setdefault(key, {})[r["_dir"]] = _overrides(root, r)
    labels = {}
    for over in groups.values():
        keys = sorted({k for o in over.values() for k in o} - _NOT_A_POINT)
        varying = [k for k in keys if len({o.get(k) for o in over.values()}) > 1]
        labels.update({d: " ".join(f"{k}={o[k]}" for k in varying if k in o) for d, o in over.items()})
    return labels


def _natural(name: str) -> tuple:
    """Sort key that puts a sweep's job ``10_...`` after ``2_...``."""
    head, _, tail = name.partition("_")
    return (int(head), tail) if head.isdigit() else (float("inf"), name)


def _fmt(mean, std) -> str:
    if mean is None:
        return "—"
    return f"{mean:.3g} ± {std:.2g}" if std is not None else f"{mean:.3g}"


def table_rows(results: list[dict], root: str = ".", notes: list[str] | None = None) -> list[dict]:
    """One row per result, with the ratio to the matching EIC point (:func:`eic_reference`; notes about
    ambiguous matches go to ``notes``) and the paper's numbers."""
    notes = [] if notes is None else notes
    order = {"eic": 0, "gpmpc": 1, "oracle": 2}
    results = sorted(results, key=lambda r: (r["robot"], r.get("mismatch", ""), r["trajectory"],
                                             order.get(r["controller"], 9), _natural(r["_dir"])))
    points = point_labels(root, results)
    eic: dict[tuple, list[dict]] = {}
    for r in results:
        if r["controller"] == "eic":
            eic.setdefault((r["robot"], r.get("mismatch"), r["trajectory"]), []).append(r)
    rows = []
    for r in results:
        th, al = metric_keys(r["robot"], r["metrics"])
        traj = TRAJ_KEYS.get(r["trajectory"], r["trajectory"])
        group = eic.get((r["robot"], r.get("mismatch"), r["trajectory"]), [])
        base = r if r["controller"] == "eic" else eic_reference(root, r, group, notes)
        paper = PAPER.get(r["robot"], {}).get((traj, r["controller"]), {})
        row = {
            "robot": r["robot"], "mismatch": r.get("mismatch", ""), "trajectory": traj,
            "controller": r["controller"], "point": points.get(r["_dir"], ""), "runs": r["n_runs"],
            "falls": r["n_failed"],
        }
        for key in (th, al):
            m = r["metrics"].get(key) or {}
            row[key] = m.get("mean")
            row[f"{key}_std"] = m.get("std")
            b = (base["metrics"].get(key) or {}).get("mean") if base else None
            row[f"{key}_vs_eic"] = (m.get("mean") / b) if (b and m.get("mean") is not None) else None
            # the paper's statistic (RMS ± std of |e(t)| over time and runs); absent in older results.json
            pooled = (r.get("metrics_pooled") or {}).get(key, {})
            row[f"{key}_pooled"] = pooled.get("rms")
            row[f"{key}_pooled_std"] = pooled.get("std")
            p = paper.get(key)
            row[f"paper_{key}"] = p[0] if p else None
            row[f"paper_{key}_std"] = p[1] if p else None
        solve = ((r.get("mpc") or {}).get("solve_time_ms") or {}) if isinstance(r.get("mpc"), dict) else {}
        row["solve_ms"] = solve.get("median") if isinstance(solve, dict) else None
        row["dir"] = r["_dir"]
        row["_metrics"] = (th, al)  # the table's columns for this robot (not written to the CSV)
        rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    if not rows:
        return ""
    th, al = rows[0]["_metrics"]
    point = any(r.get("point") for r in rows)  # a column of its own only where a sweep varied more
    head = ["mismatch", "trajectory", "controller", *(["point"] if point else []), "falls", th, "× EIC", al,
            "× EIC", f"{th} pooled", f"{al} pooled", f"paper {th}", f"paper {al}", "solve ms"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ratio = [f"{r[f'{k}_vs_eic']:.2f}" if r[f"{k}_vs_eic"] is not None else "—" for k in (th, al)]
        cells = [r["mismatch"], r["trajectory"], r["controller"], *([r.get("point") or "—"] if point else []),
                 f"{r['falls']}/{r['runs']}",
                 _fmt(r[th], r[f"{th}_std"]), ratio[0], _fmt(r[al], r[f"{al}_std"]), ratio[1],
                 _fmt(r[f"{th}_pooled"], r[f"{th}_pooled_std"]), _fmt(r[f"{al}_pooled"], r[f"{al}_pooled_std"]),
                 _fmt(r[f"paper_{th}"], r[f"paper_{th}_std"]), _fmt(r[f"paper_{al}"], r[f"paper_{al}_std"]),
                 f"{r['solve_ms']:.0f}" if r["solve_ms"] else "—"]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def comparison_figures(root: str, results: list[dict], notes: list[str] | None = None) -> list[str]:
    """One Fig. 7 / Fig. 9-style overlay of all controllers per (robot, mismatch, trajectory) group; a
    truncated or foreign ``rollouts.npz`` is named (a warning and a line in ``notes``) and left out."""
    import zipfile

    import numpy as np

    from gpbal.plots import plot_controller_comparison
    from gpbal.robots import ROBOTS, make_robot

    groups: dict[tuple, dict[str, dict]] = {}
    for r in results:
        npz = os.path.join(root, r["_dir"], "rollouts.npz")
        if os.path.exists(npz) and r["robot"] in ROBOTS:
            try:
                with np.load(npz, allow_pickle=False) as z:
                    data = {k: z[k] for k in ("t", "state", "reference", "alpha_d", "fail_time")}
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
                note = f"{os.path.relpath(npz, root)}: left out of the figures, not readable ({err})"
                print(f"warning: {note}", file=sys.stderr)
                if notes is not None:
                    notes.append(note)
                continue
            groups.setdefault((r["robot"], r.get("mismatch", "none"), r["trajectory"]), {})[r["controller"]] = data
    paths = []
    for (robot, mismatch, traj), rollouts in sorted(groups.items()):
        name = f"fig_compare_{robot}_{mismatch}_{TRAJ_KEYS.get(traj, traj)}.png"
        paths.append(plot_controller_comparison(make_robot(robot), rollouts, os.path.join(root, name),
                                                title=f"{robot} / {mismatch} / {traj}"))
    return paths


def compare(root: str, figures: bool = True, theorem1: bool | None = None, n_boot: int = 2000,
            seed: int = 0) -> str:
    """Write ``table.md`` / ``table.csv`` (and comparison figures) under ``root``; return the markdown.

    Args:
        root: the sweep directory; figures: also write the PNGs;
        theorem1: the Theorem 1 analysis: None detects an N / nu sweep, True forces it, False skips it;
        n_boot, seed: its bootstrap replicates and seed.
    """
    notes: list[str] = []
    results = load_results(root, skipped=notes)
    rows = table_rows(results, root, notes)
    if figures:
        comparison_figures(root, results, notes)
    md = ""
    for robot in sorted({r["robot"] for r in rows}):
        md += f"\n### {robot}\n\n" + markdown([r for r in rows if r["robot"] == robot])
    if notes:
        md += "\nNotes:\n\n" + "".join(f"- {n}\n" for n in notes)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=sorted({k for r in rows for k in r if not k.startswith("_")}),
                            extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(os.path.join(root, "table.md"), lambda fh: fh.write(md.encode()))
    atomic_write(os.path.join(root, "table.csv"), lambda fh: fh.write(buf.getvalue().encode()))
    from gpbal.analysis.mismatch import is_gap_sweep, mismatch_report

    if is_gap_sweep(results):
        md += mismatch_report(root, results, figures=figures)
    if theorem1 is not False:
        from gpbal.analysis import analyse

        md += analyse(root, results, figures=figures, force=bool(theorem1), n_boot=n_boot, seed=seed) or ""
    return md


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sweep_dir", help="a Hydra multirun directory (or any directory of results.json)")
    parser.add_argument("--no-figures", action="store_true", help="tables only")
    parser.add_argument("--theorem1", action="store_true",
                        help="Theorem 1 / Fig. 10 analysis even if no N / nu sweep is detected")
    parser.add_argument("--no-theorem1", action="store_true", help="skip the Theorem 1 analysis")
    parser.add_argument("--n-boot", type=int, default=2000, help="bootstrap replicates (default 2000)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    args = parser.parse_args(argv)
    if args.theorem1 and args.no_theorem1:
        parser.error("--theorem1 and --no-theorem1 exclude each other")
    theorem1 = True if args.theorem1 else (False if args.no_theorem1 else None)
    try:
        print(compare(args.sweep_dir, figures=not args.no_figures, theorem1=theorem1, n_boot=args.n_boot,
                      seed=args.seed))
        print(f"wrote {os.path.join(args.sweep_dir, 'table.md')} and table.csv")
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        line = disk_error_line(err)
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
