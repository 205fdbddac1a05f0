"""The Theorem 1 / Fig. 10 report of a sweep directory: ``theorem1.md``, ``theorem1.csv`` (one row per point) and
``theorem1.json`` (points with their contour vertices, trends, nu choice, settings, notes), plus figures.
Entry point :func:`analyse`; ``python -m gpbal.compare DIR`` calls it when the sweep varies N and/or nu."""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from gpbal.analysis.hull import convex_hull
from gpbal.analysis.sweep import Point, is_theorem1_sweep, load_point, point_row
from gpbal.analysis.trends import nu_choice, trends
from gpbal.io import atomic_write, write_json

COLUMNS = [("controller", "controller", "{}"), ("n_train", "N", "{}"), ("nu", "nu", "{:g}"),
           ("split_seed", "split", "{}"), ("falls", "falls", "{}"), ("e_ss_median", "e_ss median", "{:.3g}"),
           ("e_ss_iqr", "e_ss IQR", "{:.2g}"), ("e_ss_p95", "e_ss p95", "{:.3g}"),
           ("sigma_alpha_mean", "mean ‖Σ_α‖", "{:.3g}"), ("e_ss_bound", "bound", "{:.3g}"),
           ("condition_46_holds", "(46)", "{}"), ("within_bound", "within bound", "{:.2f}"),
           ("contour_area", "contour area", "{:.3g}")]


def _f(value, fmt: str = "{:.3g}") -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "—"
    if isinstance(value, float) and np.isinf(value):
        return "∞"
    return fmt.format(value)


def _scales(robot: str) -> tuple[float, float]:
    try:
        from gpbal.robots import make_robot

        r = make_robot(robot)
        return float(r.theta_metric[1]), float(r.alpha_metric[1])
    except (ValueError, KeyError, TypeError):  # an unknown robot: contours in SI
        return 1.0, 1.0


def group_markdown(robot: str, mismatch: str, trajectory: str, rows: list[dict], tr: list[dict],
                   choice: list[dict], settings: dict) -> str:
    """One (robot, mismatch, trajectory) group: the point table, the trends and the nu choice."""
    rm = [k for k in rows[0] if k.startswith("rmse_") and not k.endswith("_std")]
    head = [h for _, h, _ in COLUMNS[:8]] + rm + [h for _, h, _ in COLUMNS[8:]]
    lines = [f"\n### {robot} / {mismatch} / {trajectory}\n",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [_f(r[k], f) if k != "falls" else f"{r['falls']}/{r['runs']}" for k, _, f in COLUMNS[:8]]
        cells += [f"{_f(r[k])} ± {_f(r.get(k + '_std'), '{:.2g}')}" for k in rm]
        cells += [_f(r.get(k), f) for k, _, f in COLUMNS[8:]]
        lines.append("| " + " | ".join(cells) + " |")
    if tr:
        lines += ["", f"Trends: Spearman rho, {100 * settings['level']:.0f} % bootstrap CI ({settings['n_boot']} "
                  f"resamples: the runs within each point, and the points within a setting that several share, seed "
                  f"{settings['seed']}).", "",
                  "| trend | given | points | rho | CI | note |", "|---|---|---|---|---|---|"]
        for t in tr:
            given = ", ".join(f"{k} = {v}" for k, v in t["given"].items()) or "all"
            ci = f"[{_f(t['ci_low'], '{:.2f}')}, {_f(t['ci_high'], '{:.2f}')}]"
            lines.append(f"| {t['y']} vs {t['x']} | {given} | {t['n_points']} | {_f(t['rho'], '{:.2f}')} | {ci} | "
                         f"{t.get('note', '')} |")
    for c in choice:
        levels = ", ".join(f"nu={lv['nu']:g}: {_f(lv['e_ss_median'])} ({lv['falls']}/{lv['runs']} falls)"
                           for lv in c["levels"])
        lines += ["", f"nu at N = {c['n_train']}: best (lowest median e_ss, no falls) nu = {_f(c['best_nu'], '{:g}')}; "
                  f"smallest nu with falls: {_f(c['smallest_failing_nu'], '{:g}')}. Levels: {levels}."]
    return "\n".join(lines) + "\n"


def analyse(root: str, results: list[dict], figures: bool = True, force: bool = False, n_boot: int = 2000,
            seed: int = 0, level: float = 0.95) -> str | None:
    """Write the Theorem 1 report of ``root`` and return its markdown (None when ``root`` is not an N / nu sweep
    and ``force`` is off).

    Args:
        root: the sweep directory; results: its ``results.json`` contents, each with ``_dir``
            (:func:`gpbal.compare.load_results`); figures: write the PNGs; force: analyse whatever varies;
        n_boot, seed, level: the bootstrap's replicates, seed and CI coverage.
    """
    scales: dict[str, tuple[float, float]] = {}
    for r in results:
        scales.setdefault(r["robot"], _scales(r["robot"]))
    points = [load_point(root, r, scales[r["robot"]]) for r in results]
    if not force and not is_theorem1_sweep(points):
        return None
    settings = {"n_boot": n_boot, "seed": seed, "level": level,
                "e_ss": "largest ‖[e_θ, e_α]‖ (SI) over the final eval.steady_fraction of a run; table "
                        "columns over the runs that did not fall, trends with falls ranked worst",
                "within_bound": "fraction of all runs (falls count as outside) with e_ss <= bound"}
    groups: dict[tuple, list[Point]] = {}
    for p in points:
        groups.setdefault(p.group, []).append(p)
    report = {"settings": settings, "groups": [], "notes": [n for p in points for n in p.notes]}
    md = (f"\n## Theorem 1 / Fig. 10 analysis\n\ne_ss: {settings['e_ss']}. Within bound: {settings['within_bound']}. "
          "Contour area: of the convex hull of the steady-window (‖e_θ‖, ‖e_α‖) samples, robot units.\n")
    all_rows = []
    for (robot, mismatch, traj), pts in sorted(groups.items()):
        pts.sort(key=lambda p: (p.is_gp, p.n_train or 0, p.nu or 0.0, p.split_seed or 0, p.dir))
        rows = [point_row(p) for p in pts]
        tr, choice = trends(pts, n_boot=n_boot, seed=seed), nu_choice(pts)
        md += group_markdown(robot, mismatch, traj, rows, tr, choice, settings)
        figs = []
        if figures:
            from gpbal.analysis.figures import plot_bound, plot_contours

            tag, title = f"{robot}_{mismatch}_{traj}", f"{robot} / {mismatch} / {traj}"
            figs.append(plot_contours(pts, os.path.join(root, f"fig10_contours_{tag}.png"), scales[robot], title))
            gp_rows = [r for r, p in zip(rows, pts, strict=True) if p.is_gp]
            figs.append(plot_bound(gp_rows, os.path.join(root, f"fig_e_ss_vs_bound_{tag}.png"), title))
        contours = [convex_hull(p.samples).tolist() if p.samples is not None else None for p in pts]
        report["groups"].append({"robot": robot, "mismatch": mismatch, "trajectory": traj,
                                 "points": [{**r, "contour": c} for r, c in zip(rows, contours, strict=True)],
                                 "trends": tr, "nu_choice": choice,
                                 "figures": [os.path.basename(f) for f in figs if f]})
        all_rows += rows
    unbounded = [r["dir"] for r in all_rows if r["n_train"] is not None and r["e_ss_bound"] is None]
    if unbounded:
        report["notes"].append(f"no finite Theorem 1 bound (condition (46) fails or no theorem1 entry) at "
                               f"{len(unbounded)}/{sum(r['n_train'] is not None for r in all_rows)} GP points")
    if report["notes"]:
        md += "\nNotes:\n" + "".join(f"- {n}\n" for n in report["notes"])
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in all_rows for k in r)))
    writer.writeheader()
    writer.writerows(all_rows)
    atomic_write(os.path.join(root, "theorem1.md"), lambda fh: fh.write(md.encode()))
    atomic_write(os.path.join(root, "theorem1.csv"), lambda fh: fh.write(buf.getvalue().encode()))
    write_json(os.path.join(root, "theorem1.json"), report)
    return md
