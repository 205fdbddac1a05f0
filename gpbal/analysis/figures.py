"""Fig. 10-style figures of a sweep: convex-hull contours of the steady-state (||e_theta||, ||e_alpha||) samples,
one colour per N (Fig. 10(a)) or per nu (Fig. 10(b)); and the measured e_ss against Theorem 1's bound and
against gp_alpha's error bound. House style of :mod:`gpbal.plots` (Agg, its ``_save``)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpbal.analysis.hull import convex_hull  # noqa: E402
from gpbal.analysis.sweep import Point  # noqa: E402
from gpbal.plots import _save, _unit  # noqa: E402


def contour_layout(points: list[Point]) -> tuple[str | None, str | None]:
    """(panel key, colour key) among ``"n_train"``/``"nu"``: colour by what varies, one panel per nu when
    both vary (the Theorem 1 grid)."""
    gp = [p for p in points if p.is_gp]
    vary = [k for k in ("n_train", "nu") if len({getattr(p, k) for p in gp}) > 1]
    if len(vary) == 2:
        return "nu", "n_train"
    return None, (vary[0] if vary else None)


def _label(key: str | None, value) -> str:
    return {"n_train": f"N = {value}", "nu": f"nu = {value:g}" if value is not None else "nu = ?"}.get(key, "GP")


def _sets(drawn: list[Point], panel_key, panel_value, colour_key, colours: list, cmap) -> list[tuple]:
    """(label, colour, points) per curve of one panel: non-GP references in black, then one per colour value."""
    refs = sorted({p.results["controller"] for p in drawn if not p.is_gp})
    out = [(c, "k", [p for p in drawn if not p.is_gp and p.results["controller"] == c]) for c in refs]
    gp = [p for p in drawn if p.is_gp and (panel_key is None or getattr(p, panel_key) == panel_value)]
    for i, cv in enumerate(colours):
        pts = [p for p in gp if colour_key is None or getattr(p, colour_key) == cv]
        out.append((_label(colour_key, cv), cmap(i), pts))
    return out


def plot_contours(points: list[Point], path: str, scales: tuple[float, float], title: str = "") -> str | None:
    """Convex hull of every setting's steady-window samples (replicates pooled) with its median marked.

    Args:
        points: one group's points; those with ``samples`` (``S x 2``, robot units) are drawn, controllers
            without GPs (EIC) in black as the reference in every panel.
        path: PNG to write; scales: (theta, alpha) metric scales, for the axis units.

    Returns:
        ``path``, or None when no point has samples (no ``rollouts.npz``).
    """
    drawn = [p for p in points if p.samples is not None]
    if not drawn:
        return None
    panel_key, colour_key = contour_layout(points)
    panels = sorted({getattr(p, panel_key) for p in drawn if p.is_gp}) if panel_key else [None]
    colours = sorted({getattr(p, colour_key) for p in drawn if p.is_gp}) if colour_key else [None]
    cmap = plt.get_cmap("viridis", max(len(colours), 2))
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 5), squeeze=False)
    for ax, pv in zip(axes[0], panels, strict=True):
        for label, colour, pts in _sets(drawn, panel_key, pv, colour_key, colours, cmap):
            if not pts:
                continue
            s = np.concatenate([p.samples for p in pts])
            falls = sum(int(p.failed.sum()) for p in pts)
            runs = sum(p.failed.size for p in pts)
            if not len(s):  # every run fell: no steady samples, but the legend says so
                ax.plot([], [], color=colour, label=f"{label} (all {runs} runs fell)")
                continue
            hull = convex_hull(s)
            closed = np.vstack([hull, hull[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color=colour, lw=1.5, ls="--" if isinstance(colour, str) else "-",
                    label=f"{label} ({falls}/{runs} falls)")
            med = np.median(s, axis=0)
            ax.plot(med[0], med[1], "o", color=colour, ms=5)
        ax.set_xlabel(f"||e_theta|| ({_unit(scales[0])})")
        ax.set_ylabel(f"||e_alpha|| ({_unit(scales[1])})")
        ax.set_title(_label(panel_key, pv) if panel_key else "steady-state error contours (convex hull)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def plot_bound(rows: list[dict], path: str, title: str = "") -> str:
    """(a) median e_ss (IQR bars, p95 ticks) against the Theorem 1 bound, with y = x; (b) the same against
    gp_alpha's error bound. ``rows``: :func:`gpbal.analysis.sweep.point_row` of the GP points; colour by N, or
    by nu when only nu varies."""
    key = "nu" if len({r["n_train"] for r in rows}) <= 1 and len({r["nu"] for r in rows}) > 1 else "n_train"
    values = sorted({r[key] for r in rows}, key=lambda v: (v is None, v))
    cmap = plt.get_cmap("viridis", max(len(values), 2))
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    for a, xkey, xlabel in ((ax[0], "e_ss_bound", "Theorem 1 bound e_ss (47)-(48)"),
                            (ax[1], "gp_error_alpha_max", "max_k beta_alpha sqrt(Sigma_alpha)")):
        pts = [r for r in rows if r[xkey] is not None and r["e_ss_median"] is not None]
        if not pts:
            why = "condition (46) fails at every point:\nno finite bound" if xkey == "e_ss_bound" else "no data"
            a.text(0.5, 0.5, why, ha="center", va="center", transform=a.transAxes)
            a.set_xticks([])
            a.set_yticks([])
            a.set_xlabel(xlabel)
            continue
        for r in pts:
            c = cmap(values.index(r[key]))
            err = [[r["e_ss_median"] - r["e_ss_q25"]], [r["e_ss_q75"] - r["e_ss_median"]]]
            a.errorbar(r[xkey], r["e_ss_median"], yerr=err, fmt="o", color=c, capsize=3)
            a.plot(r[xkey], r["e_ss_p95"], "_", color=c, ms=10)
        for i, v in enumerate(values):
            a.plot([], [], "o", color=cmap(i), label=_label(key, v))
        xs = [r[xkey] for r in pts]
        if xkey == "e_ss_bound":
            lim = [min(min(xs), min(r["e_ss_q25"] for r in pts)), max(max(xs), max(r["e_ss_p95"] for r in pts))]
            a.plot(lim, lim, "k:", lw=1, label="e_ss = bound")
        if min(xs) > 0 and max(xs) / min(xs) > 3:  # log only where the points span a range worth it
            a.set_xscale("log")
        a.set_xlabel(xlabel)
        a.set_ylabel("measured e_ss (median, IQR, p95)")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8, loc="best")
    fig.suptitle(title)
    return _save(fig, path)


def plot_learning_curves(c, path: str, title: str = "") -> str:
    """Learning curves on log-log axes: each draw a thin line, the median over draws thick with the draw IQR
    shaded; one panel per metric (closed-loop errors first, then the GP errors along the path).

    Args:
        c: :class:`gpbal.analysis.learning_curve.Curves` of one arm; path: PNG to write.
    """
    from gpbal.analysis.learning_curve import METRICS

    keys = ["steady_rmse_theta", "steady_rmse_alpha", "e_ss", "gp_error_path_alpha", "gp_error_path_theta",
            "gp_bound_path_alpha"]
    ns = np.asarray(c.ns, dtype=float)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, key in zip(axes.ravel(), keys, strict=True):
        v = c.values[key]
        finite = np.where(np.isfinite(v), v, np.nan)
        for d in range(v.shape[0]):
            ax.plot(ns, finite[d], color="0.6", lw=0.8, alpha=0.7)
        med = np.nanmedian(finite, axis=0) if np.isfinite(finite).any() else np.full(ns.size, np.nan)
        q25, q75 = (np.nanpercentile(finite, q, axis=0) for q in (25, 75))
        ax.fill_between(ns, q25, q75, color="C0", alpha=0.25, label="draw IQR")
        ax.plot(ns, med, "o-", color="C0", lw=2, label=f"median of {v.shape[0]} draws")
        falls = c.falls.sum(0)
        for x, f in zip(ns, falls, strict=True):
            if f:
                ax.annotate(f"{f} falls", (x, ax.get_ylim()[1]), fontsize=7, color="C3", ha="center", va="top")
        ax.set_xscale("log")
        if np.nanmin(finite) > 0:
            ax.set_yscale("log")
        ax.set_xlabel("training-set size N")
        ax.set_title(METRICS[key][0], fontsize=10)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)
