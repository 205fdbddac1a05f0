"""Trend statistics of a Theorem 1 / Fig. 10 sweep: Spearman's rho (bootstrap CI) of the measured steady-state
error against N, against the bound and against the GP error bound, of mean ||Sigma_alpha|| against nu; and for
a nu sweep the best nu and the smallest nu at which the robot falls.

A point's e_ss statistic is the median over *all* its runs with falls ranked worst (``+inf``): a setting that
balances half its runs must not look better than one that balances all of them because only its lucky runs
are left. Without falls it is the plain median.
"""

from __future__ import annotations

import numpy as np

from gpbal.analysis.stats import bootstrap_spearman, distribution, median_stat, pooled_mean_stat, spearman
from gpbal.analysis.sweep import Point


def _bound(p: Point) -> float | None:
    b = (p.results.get("theorem1") or {}).get("e_ss_bound")
    return float(b) if b is not None and np.isfinite(b) else None


def _gp_error(p: Point) -> float | None:
    v = ((p.results.get("theorem1") or {}).get("gp_error_bound_alpha") or {}).get("max")
    return float(v) if v is not None else None


#: what a trend can rank: the full-state e_ss of Theorem 1, or one of its position parts (Fig. 10(a)'s axes)
_Y = {"e_ss": "median e_ss (falls ranked worst)",
      "e_ss_theta1": "median e_ss of ‖e_θ1‖ (falls ranked worst)",
      "e_ss_alpha1": "median e_ss of ‖e_α1‖ (falls ranked worst)"}


def _e_ss_trend(name: str, x_name: str, pts: list[Point], xs: list[float], given: dict, n_boot: int,
                seed: int, y: str = "e_ss") -> dict:
    out = {"name": name if y == "e_ss" else name.replace("e_ss", y, 1), "x": x_name, "y": _Y[y], "given": given}
    runs = [p.e_ss if y == "e_ss" else p.parts.get(y) for p in pts]
    if any(r is None for r in runs):
        out.update(bootstrap_spearman([], [], n_boot=0), note=f"{y} missing from some results.json")
        return out
    out.update(bootstrap_spearman(xs, runs, median_stat, n_boot=n_boot, seed=seed))
    return out


def _sigma_trend(pts: list[Point], given: dict, n_boot: int, seed: int) -> dict:
    out = {"name": "sigma_alpha_vs_nu", "x": "nu", "y": "mean ‖Σ_α‖", "given": given}
    xs = [p.nu for p in pts]
    if all(p.sigma_runs is not None for p in pts):
        out.update(bootstrap_spearman(xs, [p.sigma_runs for p in pts], pooled_mean_stat, n_boot=n_boot, seed=seed))
        return out
    # without rollouts.npz there are no per-run values to resample: rho of the results.json means, no CI
    y = [((p.results.get("mpc") or {}).get("sigma_alpha") or {}).get("mean") for p in pts]
    ok = [i for i, v in enumerate(y) if v is not None]
    rho = spearman(np.array(xs)[ok], np.array(y, dtype=float)[ok]) if len(ok) >= 3 else np.nan
    out.update(rho=float(rho) if np.isfinite(rho) else None, ci_low=None, ci_high=None, n_boot=0, n_valid=0,
               n_points=len(ok), seed=seed, note="no rollouts.npz: no per-run Sigma_alpha, no CI")
    return out


def trends(points: list[Point], n_boot: int = 2000, seed: int = 0) -> list[dict]:
    """Every trend the sweep's GP points support (one group: same robot, mismatch, trajectory).

    e_ss vs N per nu level (also its position parts ``e_ss_theta1``, ``e_ss_alpha1``: the full-state e_ss is the
    theorem's quantity, but its velocity part can dominate it: fig10a, N = 400, ||e|| = 1.046 with e_theta2 = -1.045
    rad/s, e_theta1 = 0.024 rad at the maximum) and
    pooled when nu varies too, mean ||Sigma_alpha|| vs nu per N level (and pooled),
    e_ss vs the bound over the points where condition (46) holds, e_ss vs gp_alpha's error bound max_k
    beta ||Sigma_alpha^1/2|| (the quantity the bound grows with; defined even where (46) fails). Each uses
    ``seed``: the same sweep gives the same CIs.
    """
    gp = [p for p in points if p.is_gp]
    ns = sorted({p.n_train for p in gp})
    nus = sorted({p.nu for p in gp if p.nu is not None})
    out = []
    if len(ns) > 1:
        for nu in nus or [None]:
            sel = [p for p in gp if p.nu == nu]
            if len({p.n_train for p in sel}) > 1:
                for y in _Y:  # the theorem's full-state e_ss, then the position errors Fig. 10(a) plots
                    out.append(_e_ss_trend("e_ss_vs_n_train", "N", sel, [p.n_train for p in sel], {"nu": nu},
                                           n_boot, seed, y))
        if len(nus) > 1:
            out.append(_e_ss_trend("e_ss_vs_n_train", "N", gp, [p.n_train for p in gp], {}, n_boot, seed))
    if len(nus) > 1:
        with_nu = [p for p in gp if p.nu is not None]
        for n in ns:
            sel = [p for p in with_nu if p.n_train == n]
            if len({p.nu for p in sel}) > 1:
                out.append(_sigma_trend(sel, {"n_train": n}, n_boot, seed))
        if len(ns) > 1:
            out.append(_sigma_trend(with_nu, {}, n_boot, seed))
    if len(gp) > 1:
        bounded = [p for p in gp if _bound(p) is not None]
        t = _e_ss_trend("e_ss_vs_bound", "e_ss bound", bounded, [_bound(p) for p in bounded], {}, n_boot, seed)
        if len(bounded) < len(gp):
            t["note"] = f"condition (46) fails (no finite bound) at {len(gp) - len(bounded)}/{len(gp)} points"
        out.append(t)
        errs = [p for p in gp if _gp_error(p) is not None]
        out.append(_e_ss_trend("e_ss_vs_gp_error_alpha", "gp_α error bound max β_α √Σ_α", errs,
                               [_gp_error(p) for p in errs], {}, n_boot, seed))
    return out


def nu_choice(points: list[Point]) -> list[dict]:
    """Per N with several nu: each nu level (replicate points pooled), the best nu (lowest median e_ss among
    the levels without a fall) and the smallest nu with any fall (balance lost)."""
    gp = [p for p in points if p.is_gp and p.nu is not None]
    out = []
    for n in sorted({p.n_train for p in gp}):
        sel = [p for p in gp if p.n_train == n]
        nus = sorted({p.nu for p in sel})
        if len(nus) < 2:
            continue
        levels = []
        for nu in nus:
            e = np.concatenate([p.e_ss for p in sel if p.nu == nu])
            levels.append({"nu": nu, "runs": int(e.size), "falls": int(np.isinf(e).sum()),
                           "e_ss_median": distribution(e)["median"]})
        stable = [lv for lv in levels if lv["falls"] == 0 and lv["e_ss_median"] is not None]
        best = min(stable, key=lambda lv: lv["e_ss_median"]) if stable else None
        failing = [lv["nu"] for lv in levels if lv["falls"] > 0]
        out.append({"n_train": n, "levels": levels, "best_nu": best["nu"] if best else None,
                    "best_e_ss_median": best["e_ss_median"] if best else None,
                    "smallest_failing_nu": min(failing) if failing else None})
    return out
