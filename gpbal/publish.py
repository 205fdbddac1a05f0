"""Write ``gpbal-reproduce``'s tables into the project's text: the README's results tables and
``docs/results.md``'s generated section come from a reproduction's output, not from copying.

A document holds one block per experiment between two markers::

    <!-- gpbal-reproduce:table1 -->
    ...generated, replaced on every publish...
    <!-- /gpbal-reproduce:table1 -->

``python -m gpbal.publish <out>`` (or ``gpbal-reproduce ... --publish`` after a run) writes them:
:func:`publish` reads ``<out>/reproduce.json`` (written by :func:`gpbal.reproduce.main`), refuses a ``--quick``
reproduction (a pipeline check, not results), and replaces the blocks of the experiments that reproduction ran;
blocks of other experiments are left as they are, so a document may hold tables of different commits, each
block naming its own. The README gets a compact EIC → GP table per robot (Tables I and II), ``docs/results.md``
each experiment's full comparison (:func:`gpbal.compare.compare`'s markdown).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import sys

from gpbal.io import atomic_write
from gpbal.paper import PAPER

__all__ = ["main", "publish", "readme_table", "replace_block"]

#: the README's compact tables: which experiment, which robot, and the two metrics with their format
README_TABLES = {"table1": ("furuta", ("rmse_theta_deg", "rmse_alpha_deg"), "{:.2f}", "{:.3g}"),
                 "table2": ("bikebot", ("rmse_position_m", "rmse_roll_deg"), "{:.3f}", "{:.3g}")}


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- gpbal-reproduce:{name} -->", f"<!-- /gpbal-reproduce:{name} -->"


def replace_block(text: str, name: str, body: str, where: str = "the document") -> str:
    """``text`` with the block ``name`` replaced by ``body``; ``ValueError`` naming ``where`` and the markers
    when the block is missing or not closed."""
    begin, end = _markers(name)
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise ValueError(f"{where} has no block {begin} ... {end} to write the {name} tables into")
    return pattern.sub(lambda _: f"{begin}\n{body.strip()}\n{end}", text, count=1)


def _rows(root: str) -> list[dict]:
    with open(os.path.join(root, "table.csv"), newline="") as fh:
        return list(csv.DictReader(fh))


def _num(value: str | None) -> float | None:
    return float(value) if value not in (None, "") else None


def readme_table(rows: list[dict], robot: str, metrics: tuple[str, str], fmt: tuple[str, str]) -> str:
    """One line per (mismatch, trajectory) cell: the paper's EIC → GP numbers and ours, per-run RMSE means,
    ``tracking / balance``; falls appended when a controller fell. ``rows``: ``table.csv``'s rows."""
    cells: dict[tuple[str, str], dict[str, dict]] = {}
    for r in rows:
        if r["robot"] == robot and not r.get("point"):
            cells.setdefault((r["mismatch"], r["trajectory"]), {})[r["controller"]] = r
    lines = ["| cell | paper | ours | falls (EIC / GP) |", "| --- | --- | --- | --- |"]
    for (mismatch, traj), by in sorted(cells.items(), key=lambda kv: (kv[0][1], kv[0][0] != "none", kv[0][0])):
        if "eic" not in by or "gpmpc" not in by:
            continue
        paper = PAPER.get(robot, {})
        theirs = [(paper.get((traj, "eic"), {}).get(m), paper.get((traj, "gpmpc"), {}).get(m)) for m in metrics]
        their = " / ".join(f"{e[0]:g} → {g[0]:g}" for e, g in theirs if e and g) \
            if mismatch == "none" and all(e and g for e, g in theirs) else "—"
        ours = " / ".join(f"{f.format(_num(by['eic'][m]))} → {f.format(_num(by['gpmpc'][m]))}"
                          for m, f in zip(metrics, fmt, strict=True))
        falls = f"{by['eic']['falls']}/{by['eic']['runs']} / {by['gpmpc']['falls']}/{by['gpmpc']['runs']}"
        name = f"{traj.replace('_', ' ')}, {'nominal' if mismatch == 'none' else mismatch.replace('_', ' ')}"
        lines.append(f"| {name} | {their} | {ours} | {falls} |")
    return "\n".join(lines) + "\n"


def _point_commits(root: str) -> list[str]:
    """The commits recorded in the sweep's ``results.json`` files (``code.commit``; ``unknown`` for files
    written before the field existed)."""
    found = set()
    for dirpath, _, files in os.walk(root):
        if "results.json" in files:
            try:
                with open(os.path.join(dirpath, "results.json")) as fh:
                    found.add(str((json.load(fh).get("code") or {}).get("commit", "unknown")))
            except (OSError, ValueError):
                continue
    return sorted(found)


def _stamp(report: dict, name: str, out: str) -> str:
    exp = report["experiments"][name]
    commits = _point_commits(exp["sweep"])
    points = "" if commits == [report["commit"]] else f"; its points were computed at {', '.join(commits)}"
    # the output directory by its name: where it stood on the host that ran it says nothing to a reader
    command = report["command"].replace(os.path.abspath(out), os.path.basename(os.path.abspath(out)))
    where = report.get("host") or {}
    on = (f" on {where['cpus']} cores of an {where['cpu']}, load {where['load_1min']:.1f} → "
          f"{where['load_1min_at_end']:.1f}") if where.get("load_1min") is not None else ""
    return (f"Generated by `{command}` at {report['commit']}, {report['started']} UTC "
            f"({exp['wall_min']:.1f} min{on}{points}).")


def publish(out: str, readme: str, results: str) -> list[str]:
    """Write the tables of the reproduction in ``out`` into ``readme`` and ``results`` (markdown files with
    the experiments' blocks); returns what was written, ``["README.md: table1", ...]``. ``ValueError`` before
    anything is written when the reproduction is a quick one, is missing, or a block is missing."""
    path = os.path.join(out, "reproduce.json")
    if not os.path.isfile(path):
        raise ValueError(f"{out} holds no reproduce.json: run gpbal-reproduce --out {out} first")
    with open(path) as fh:
        report = json.load(fh)
    if report.get("quick"):
        raise ValueError(f"{out} is a --quick reproduction (a pipeline check, not results): not published")
    docs = {}
    for doc in (readme, results):
        with open(doc) as fh:
            docs[doc] = fh.read()
    written = []
    for name, exp in report["experiments"].items():
        stamp = _stamp(report, name, out)
        docs[results] = replace_block(docs[results], name, f"{stamp}\n\n{exp['markdown']}", results)
        written.append(f"{os.path.basename(results)}: {name}")
        if name in README_TABLES:
            robot, metrics, *fmt = README_TABLES[name]
            table = readme_table(_rows(exp["sweep"]), robot, metrics, tuple(fmt))
            docs[readme] = replace_block(docs[readme], name, f"{table}\n{stamp}", readme)
            written.append(f"{os.path.basename(readme)}: {name}")
    for doc, text in docs.items():  # every block was found: only now is anything written
        atomic_write(doc, lambda fh, t=text: fh.write(t.encode()))
    return written


def main(argv: list[str] | None = None) -> int:
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    parser = argparse.ArgumentParser(description="write a gpbal-reproduce output's tables into the docs")
    parser.add_argument("out", help="the --out directory of a finished gpbal-reproduce run")
    parser.add_argument("--readme", default=os.path.join(repo, "README.md"))
    parser.add_argument("--results", default=os.path.join(repo, "docs", "results.md"))
    args = parser.parse_args(argv)
    try:
        for line in publish(args.out, args.readme, args.results):
            print(f"published {line}")
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
