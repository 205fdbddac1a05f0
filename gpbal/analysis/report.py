"""The Theorem 1 / Fig. 10 report of a sweep directory: ``theorem1.md``, ``theorem1.csv`` (one row per point) and
``theorem1.json`` (points with their contour vertices, trends, nu choice, settings, notes), plus figures.
Entry point :func:`analyse`; ``python -m gpbal.compare DIR`` calls it when the sweep varies N and/or nu."""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from gpbal.analysis.hull import convex_hull
from gpbal.analysis.learning_curve import (
    METRICS,
    bound_with_fixed_structure,
    curves,
    learning_trends,
    per_n_summary,
)
from gpbal.analysis.sweep import Point, is_theorem1_sweep, load_point, point_row
from gpbal.analysis.trends import nu_choice, trends
from gpbal.io import atomic_write, write_json

COLUMNS = [("controller", "controller", "{}"), ("n_train", "N", "{}"), ("nu", "nu", "{:g}"),
           ("split_seed", "split", "{}"), ("gp_modes", "inputs on", "{}"), ("falls", "falls", "{}"),
           ("e_ss_median", "e_ss median", "{:.3g}"),
           ("e_ss_iqr", "e_ss IQR", "{:.2g}"), ("e_ss_p95", "e_ss p95", "{:.3g}"),
           ("sigma_alpha_mean", "mean ‖Σ_α‖", "{:.3g}"), ("nu_sigma_over_cost", "ν‖Σ_α‖ / cost", "{:.2g}"),
           ("e_ss_bound", "bound", "{:.3g}"),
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
    head = [h for _, h, _ in COLUMNS[:9]] + rm + [h for _, h, _ in COLUMNS[9:]]
    lines = [f"\n### {robot} / {mismatch} / {trajectory}\n",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [_f(r.get(k), f) if k != "falls" else f"{r['falls']}/{r['runs']}" for k, _, f in COLUMNS[:9]]
        cells += [f"{_f(r[k])} ± {_f(r.get(k + '_std'), '{:.2g}')}" for k in rm]
        cells += [_f(r.get(k), f) for k, _, f in COLUMNS[9:]]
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


def is_learning_curve(gp_points: list[Point]) -> bool:
    """Several draws (split seeds), each at three or more N: a nested-data learning-curve sweep."""
    by_draw: dict = {}
    for p in gp_points:
        by_draw.setdefault(p.split_seed, set()).add(p.n_train)
    return len(by_draw) >= 2 and all(len(v) >= 3 for v in by_draw.values())


def learning_markdown(lc: dict, settings: dict) -> str:
    """The learning-curve section: per-N medians over draws and the trend table."""
    keys = ["steady_rmse_theta", "steady_rmse_alpha", "e_ss", "gp_error_path_alpha", "gp_error_path_theta",
            "gp_bound_path_alpha", "bound_gp_part", "gp_bound_practical_path_alpha", "gp_bound_practical_path_theta",
            "coverage_alpha", "coverage_theta", "condition_46_ratio"]
    head = ["N", "falls"] + [METRICS[k][0] for k in keys]
    lines = ["", f"Learning curves over {len(lc['draws'])} nested draws (split seeds {lc['draws']}): per N the median "
             "over draws [draw IQR] of each point's median over its runs.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, n in enumerate(lc["ns"]):
        cells = [str(n), str(lc["per_n"]["e_ss"][j]["falls"])]
        for k in keys:
            r = lc["per_n"][k][j]
            cells.append(f"{_f(r['median'])} [{_f(r['q25'])}, {_f(r['q75'])}]")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Trends: Spearman rho and log-log slope over all (draw, N) points, "
              f"{100 * settings['level']:.0f} % CIs from {settings['n_boot']} cluster-bootstrap resamples of whole "
              f"draws (seed {settings['seed']}); per draw: the median of each draw's own rho and how many are < 0.",
              "", "| y | x | points | rho | CI | slope (log-log) | CI | rho per draw | draws rho < 0 |",
              "|---|---|---|---|---|---|---|---|---|"]
    for t in lc["trends"]:
        def ci(v):
            return f"[{_f(v[0], '{:.2f}')}, {_f(v[1], '{:.2f}')}]" if v else "—"

        lines.append(f"| {t['y_label']} | {t['x_label']} | {t['points']} | {_f(t['rho'], '{:.2f}')} | "
                     f"{ci(t['rho_ci'])} | {_f(t['slope'], '{:.3f}')} | {ci(t['slope_ci'])} | "
                     f"{_f(t['rho_per_draw_median'], '{:.2f}')} | {t['draws_with_negative_rho'] or '—'} |")
    return "\n".join(lines) + "\n"


def modes_markdown(rows: list[dict]) -> str:
    """Per N, how many draws' fits chose each GP input pattern (:func:`~gpbal.analysis.sweep.mode_pattern`) and
    the median error of each: whether the fitted arm's error follows the mode its likelihood picked."""
    gp = [r for r in rows if r.get("gp_modes") and r.get("n_train") is not None]
    keys = [k for k in (gp[0] if gp else {}) if k.startswith("rmse_") and not k.endswith("_std")]
    if not gp or len({r["gp_modes"] for r in gp}) < 2:
        return ""
    lines = ["", "Input modes the fits chose (1 on, 0 off, in kernel order): draws per N and pattern, and the "
             "median over them of " + ", ".join(keys) + ".", "",
             "| N | inputs on | draws (split seeds) | " + " | ".join(keys) + " |", "|---|---|---|" + "---|" * len(keys)]
    for n in sorted({r["n_train"] for r in gp}):
        at = [r for r in gp if r["n_train"] == n]
        for pattern in sorted({r["gp_modes"] for r in at}):
            sel = [r for r in at if r["gp_modes"] == pattern]
            values = [[r[k] for r in sel if r[k] is not None] for k in keys]
            med = [_f(float(np.median(v))) if v else "—" for v in values]
            lines.append(f"| {n} | {pattern} | {len(sel)}/{len(at)} ({', '.join(str(r['split_seed']) for r in sel)}) | "
                         + " | ".join(med) + " |")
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
    gp_points = [p for p in points if p.is_gp]
    bounds = bound_with_fixed_structure(gp_points)
    for p in gp_points:
        p.results["_bound_gp_part"] = bounds[p.dir]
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
    for (robot, mismatch, traj), group_pts in sorted(groups.items()):
        arms = sorted({p.arm for p in group_pts if p.is_gp}) or [""]
        for arm in arms:  # e.g. fitted and fixed hyper-parameters are different experiments, never replicates
            pts = [p for p in group_pts if not p.is_gp or p.arm == arm]
            pts.sort(key=lambda p: (p.is_gp, p.n_train or 0, p.nu or 0.0, p.split_seed or 0, p.dir))
            name = f"{traj} / {arm}" if arm else traj
            rows = [point_row(p) for p in pts]
            tr, choice = trends(pts, n_boot=n_boot, seed=seed), nu_choice(pts)
            md += group_markdown(robot, mismatch, name, rows, tr, choice, settings)
            figs, curves_report = [], None
            tag = f"{robot}_{mismatch}_{traj}" + ("" if not arm else "_" + "".join(
                ch if ch.isalnum() else "_" for ch in arm))
            gp_pts = [p for p in pts if p.is_gp]
            if is_learning_curve(gp_pts):
                c = curves(gp_pts)
                curves_report = {"draws": c.draws, "ns": c.ns, "trends": learning_trends(c, n_boot, seed, level),
                                 "per_n": {k: per_n_summary(c, k) for k in METRICS}}
                md += learning_markdown(curves_report, settings) + modes_markdown(rows)
                if figures:
                    from gpbal.analysis.figures import plot_learning_curves

                    figs.append(plot_learning_curves(c, os.path.join(root, f"learning_curves_{tag}.png"),
                                                     f"{robot} / {mismatch} / {name}"))
            if figures:
                from gpbal.analysis.figures import plot_bound, plot_contours

                title = f"{robot} / {mismatch} / {name}"
                figs.append(plot_contours(pts, os.path.join(root, f"fig10_contours_{tag}.png"), scales[robot], title))
                gp_rows = [r for r, p in zip(rows, pts, strict=True) if p.is_gp]
                figs.append(plot_bound(gp_rows, os.path.join(root, f"fig_e_ss_vs_bound_{tag}.png"), title))
            contours = [convex_hull(p.samples).tolist() if p.samples is not None else None for p in pts]
            report["groups"].append({"robot": robot, "mismatch": mismatch, "trajectory": traj, "arm": arm,
                                     "points": [{**r, "contour": c} for r, c in zip(rows, contours, strict=True)],
                                     "trends": tr, "nu_choice": choice, "learning_curves": curves_report,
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
