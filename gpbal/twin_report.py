"""Tables I / II on the hardware twin: ``python -m gpbal.twin_report SWEEP_DIR [--n-boot 2000] [--ablation]``.

Per (mismatch, trajectory) group of a sweep's ``results.json``: every controller's cells in both statistics
(mean ± std across runs of the per-run RMSE; the paper's pooled RMS ± std of |e(t)|), falls, and the GP/EIC
ratio of the pooled RMS with a 95 % percentile-bootstrap interval over runs (runs resampled with replacement,
GP and EIC independently), beside the paper's ratio. Runs of equal length pool as ``sqrt(mean(rmse_i^2))``,
so the bootstrap needs only ``per_run`` (a fallen run is left out, as in the pooled statistic).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from gpbal.compare import METRICS, TRAJ_KEYS, load_results
from gpbal.paper import PAPER


def pooled_rms(per_run: np.ndarray) -> float:
    """The pooled RMS of equal-length runs from their RMSEs (``R``)."""
    return float(np.sqrt(np.mean(per_run**2)))


def ratio_interval(num: np.ndarray, den: np.ndarray, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Pooled-RMS ratio ``num / den`` of two sets of per-run RMSEs and its 95 % bootstrap interval."""
    rng = np.random.default_rng(seed)
    point = pooled_rms(num) / pooled_rms(den)
    i = rng.integers(0, num.size, (n_boot, num.size))
    j = rng.integers(0, den.size, (n_boot, den.size))
    boot = np.sqrt((num[i] ** 2).mean(1)) / np.sqrt((den[j] ** 2).mean(1))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return point, float(lo), float(hi)


def _runs(res: dict, key: str) -> np.ndarray:
    v = np.asarray(res["per_run"][key], dtype=float)
    ok = ~np.asarray(res["per_run"]["failed"], dtype=bool) & np.isfinite(v)
    return v[ok]


def report(root: str, n_boot: int = 2000, seed: int = 0) -> str:
    """The markdown tables of a sweep directory."""
    results = load_results(root)
    groups: dict[tuple, dict[str, dict]] = {}
    for r in results:
        groups.setdefault((r["robot"], r.get("mismatch", ""), r["trajectory"]), {})[r["controller"]] = r
    out = []
    for (robot, mismatch, traj), cells in sorted(groups.items()):
        keys = METRICS.get(robot, tuple(list(next(iter(cells.values()))["metrics"])[:2]))
        tk = TRAJ_KEYS.get(traj, traj)
        out += [f"\n### {robot} / {mismatch} / {tk}\n",
                "| controller | falls | " + " | ".join(f"{k} across runs | {k} pooled" for k in keys)
                + " | paper | × EIC pooled [95 % CI] | paper × EIC |", "|---" * (5 + 2 * len(keys)) + "|"]
        eic = cells.get("eic")
        for name in sorted(cells, key=lambda c: {"eic": 0, "gpmpc": 1, "oracle": 2}.get(c, 9)):
            r = cells[name]
            row = [name, f"{r['n_failed']}/{r['n_runs']}"]
            for k in keys:
                m, p = r["metrics"].get(k, {}), (r.get("metrics_pooled") or {}).get(k, {})
                row += [f"{m.get('mean', float('nan')):.3g} ± {m.get('std', float('nan')):.2g}",
                        f"{p.get('rms', float('nan')):.3g} ± {p.get('std', float('nan')):.2g}"]
            paper = PAPER.get(robot, {}).get((tk, name), {})
            row.append(" / ".join(f"{paper[k][0]} ± {paper[k][1]}" for k in keys if k in paper) or "—")
            ratios, paper_ratios = [], []
            base = PAPER.get(robot, {}).get((tk, "eic"), {})
            for k in keys:
                if eic is not None and name != "eic" and _runs(r, k).size and _runs(eic, k).size:
                    pt, lo, hi = ratio_interval(_runs(r, k), _runs(eic, k), n_boot, seed)
                    ratios.append(f"{pt:.2f} [{lo:.2f}, {hi:.2f}]")
                if paper and base and k in paper and name != "eic":
                    paper_ratios.append(f"{paper[k][0] / base[k][0]:.2f}")
            row += [" / ".join(ratios) or "—", " / ".join(paper_ratios) or "—"]
            out.append("| " + " | ".join(row) + " |")
    return "\n".join(out) + "\n"


def ablation(root: str, n_boot: int = 2000, seed: int = 0) -> str:
    """One row per (trajectory, plant variant) of a sweep over twin variants (``robot.plant.*`` overrides: the
    mismatch label names them): EIC and GP pooled cells, GP/EIC ratios with 95 % intervals, falls."""
    groups: dict[tuple, dict[str, dict]] = {}
    for r in load_results(root):
        groups.setdefault((r["robot"], TRAJ_KEYS.get(r["trajectory"], r["trajectory"]), r.get("mismatch", "")),
                          {})[r["controller"]] = r
    if not groups:
        raise ValueError(f"no results.json under {root}")
    robot = next(iter(groups))[0]
    keys = METRICS.get(robot, ())
    out = ["| trajectory | twin variant | EIC " + " / ".join(keys) + " | GP " + " / ".join(keys) + " | "
           + " | ".join(f"GP/EIC {k} [95 % CI]" for k in keys) + " | falls (EIC, GP) |", "|---" * (5 + len(keys)) + "|"]
    for (_, traj, mismatch), cells in sorted(groups.items()):
        eic, gp = cells.get("eic"), cells.get("gpmpc")
        if eic is None or gp is None:
            continue

        def pooled(r: dict) -> str:
            cell = r["metrics_pooled"]
            return " / ".join(f"{cell[k]['rms']:.3g} ± {cell[k]['std']:.2g}" for k in keys)

        ratios = []
        for k in keys:
            pt, lo, hi = ratio_interval(_runs(gp, k), _runs(eic, k), n_boot, seed)
            ratios.append(f"{pt:.2f} [{lo:.2f}, {hi:.2f}]")
        out.append(f"| {traj} | {mismatch} | {pooled(eic)} | {pooled(gp)} | " + " | ".join(ratios)
                   + f" | {eic['n_failed']}/{eic['n_runs']}, {gp['n_failed']}/{gp['n_runs']} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sweep_dir")
    parser.add_argument("--n-boot", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ablation", action="store_true", help="one row per twin variant (GP/EIC only)")
    args = parser.parse_args(argv)
    try:
        print((ablation if args.ablation else report)(args.sweep_dir, args.n_boot, args.seed))
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
