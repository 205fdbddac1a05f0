"""Rank statistics for the Theorem 1 sweeps: Spearman's rho with average ranks for ties, a bootstrap confidence
interval that resamples runs *within* points (and, where several points share a setting, those replicate
points too), and a distribution summary.

Written out rather than taken from scipy (not a declared dependency); the tests check it against
``scipy.stats.spearmanr`` where scipy is installed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..P along the last axis, ties given their average rank (``+inf`` ranks above every finite value).

    Args:
        x: ``... x P`` values without NaN.

    Returns:
        ``... x P`` float ranks.
    """
    x = np.asarray(x, dtype=float)
    # rank_i = #(x_j < x_i) + (#(x_j == x_i) + 1) / 2: exact average ranks, vectorised over leading axes;
    # O(P^2), and P (points of a sweep) is small
    less = (x[..., None, :] < x[..., :, None]).sum(-1)
    equal = (x[..., None, :] == x[..., :, None]).sum(-1)
    return less + (equal + 1) / 2.0


def spearman(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's rho: the Pearson correlation of the average ranks, along the last axis.

    Args:
        x, y: ``... x P`` (broadcastable), no NaN.

    Returns:
        ``...`` rho in [-1, 1]; NaN where either side has no variation (rho undefined) or ``P < 2``.
    """
    rx, ry = rankdata(x), rankdata(y)
    rx, ry = np.broadcast_arrays(rx, ry)
    dx = rx - rx.mean(-1, keepdims=True)
    dy = ry - ry.mean(-1, keepdims=True)
    den = np.sqrt((dx**2).sum(-1) * (dy**2).sum(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = (dx * dy).sum(-1) / den
    return np.where(den > 0, np.clip(rho, -1.0, 1.0), np.nan)


def median_stat(a: np.ndarray) -> np.ndarray:
    """Median over runs: ``n_boot x n`` -> ``n_boot`` (``+inf`` entries, falls, count as the largest)."""
    return np.median(a, axis=1)


def pooled_mean_stat(a: np.ndarray) -> np.ndarray:
    """Mean over all steps from per-run ``(sum, count)`` pairs: ``n_boot x n x 2`` -> ``n_boot``."""
    return a[..., 0].sum(1) / np.maximum(a[..., 1].sum(1), 1)


def bootstrap_spearman(x: Sequence[float], runs: Sequence[np.ndarray],
                       statistic: Callable[[np.ndarray], np.ndarray] = median_stat,
                       n_boot: int = 2000, seed: int = 0, level: float = 0.95,
                       resample_replicates: bool = True) -> dict:
    """Spearman's rho between a point setting and a per-point statistic of its runs, with a bootstrap CI.

    Each replicate resamples every point's runs with replacement (the point settings ``x`` stay fixed),
    recomputes the point statistics and rho; the CI is the percentile interval of the replicates whose rho is
    defined. Points that share a setting are replicates (e.g. two training draws at one N): with
    ``resample_replicates`` a replicate first redraws, with replacement, which of them fill that setting's
    slots, then resamples the runs of each drawn point afresh (a two-stage bootstrap). Without it, when one
    point's runs barely vary (every run of a GP point reaches the same periodic orbit), the CI would only
    reflect the run-to-run spread and miss the training-set draw, where the variation is.

    Args:
        x: ``P`` point settings (e.g. N, nu or the bound).
        runs: ``P`` arrays, point p's runs ``n_p x ...`` (what ``statistic`` reads).
        statistic: ``n_boot x n_p x ...`` -> ``n_boot``; default the median.
        n_boot: replicates; seed: the generator's seed (same inputs and seed, same CI); level: CI coverage.
        resample_replicates: also resample the points within each setting shared by several points (no
            effect when every setting is unique).

    Returns:
        ``{"rho", "ci_low", "ci_high", "n_boot", "n_valid", "n_points", "seed", "level"}``; rho/CI None when
        undefined (fewer than 3 points, or no variation).
    """
    x = np.asarray(x, dtype=float)
    out = {"rho": None, "ci_low": None, "ci_high": None, "n_boot": int(n_boot), "n_valid": 0,
           "n_points": int(x.size), "seed": int(seed), "level": float(level)}
    if x.size < 3 or len(runs) != x.size or any(len(r) == 0 for r in runs):
        return out
    y = np.array([statistic(np.asarray(r, dtype=float)[None])[0] for r in runs])
    rho = float(spearman(x, y))
    rng = np.random.default_rng(seed)
    runs = [np.asarray(r, dtype=float) for r in runs]

    def resampled(q: int) -> np.ndarray:  # n_boot statistics of point q's runs drawn with replacement
        return statistic(runs[q][rng.integers(0, len(runs[q]), size=(n_boot, len(runs[q])))])

    yb = np.empty((n_boot, x.size))
    for p in range(x.size):  # points in order: the stream, hence the CI, is fixed by the seed
        yb[:, p] = resampled(p)
    levels = [np.flatnonzero(x == v) for v in np.unique(x)]
    if resample_replicates and any(len(m) > 1 for m in levels):
        for members in (m for m in levels if len(m) > 1):
            picks = rng.integers(0, len(members), size=(n_boot, len(members)))
            for j, p in enumerate(members):  # slot p is filled by a drawn replicate, its runs resampled afresh
                cand = np.stack([resampled(q) for q in members], 1)  # n_boot x k
                yb[:, p] = cand[np.arange(n_boot), picks[:, j]]
    rb = spearman(x[None], yb)
    rb = rb[np.isfinite(rb)]
    if np.isfinite(rho):
        out["rho"] = rho
    if rb.size:
        tail = 100 * (1 - level) / 2
        out.update(ci_low=float(np.percentile(rb, tail)), ci_high=float(np.percentile(rb, 100 - tail)),
                   n_valid=int(rb.size))
    return out


def distribution(v: np.ndarray) -> dict:
    """Median, quartiles, IQR and 95th percentile of the finite values of ``v`` (``n``); None when empty."""
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "q25": None, "q75": None, "iqr": None, "p95": None, "n": 0}
    q25, med, q75, p95 = np.percentile(v, [25, 50, 75, 95])
    return {"median": float(med), "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25),
            "p95": float(p95), "n": int(v.size)}
