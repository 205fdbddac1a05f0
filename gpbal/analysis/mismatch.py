"""The model-gap sweep (``experiment=mismatch``): RMSE against the gap ``g`` per controller, median and IQR band
of the runs that did not fall, with falls counted; ``mismatch.md`` / ``mismatch.csv`` and one figure per
(robot, trajectory, other plant axes). ``python -m gpbal.compare DIR`` calls :func:`mismatch_report` when the
results carry plants labelled ``"<preset> g=<gap>"`` (:meth:`gpbal.robots.base.Robot.scale_gap`)."""

from __future__ import annotations

import csv
import io
import os
import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpbal.analysis.stats import distribution  # noqa: E402
from gpbal.io import atomic_write  # noqa: E402
from gpbal.plots import _save  # noqa: E402

_GAP = re.compile(r"^(?P<preset>\S+) g=(?P<g>[0-9.eE+-]+)(?P<rest>.*)$")
ORDER = ("eic", "gpmpc", "gpmpc_robust", "oracle")


def parse_gap(mismatch: str) -> tuple[str, float, str] | None:
    """``"vendor_gap g=0.5,tau_c=0.01"`` -> ``("vendor_gap", 0.5, "tau_c=0.01")``; None without a gap."""
    m = _GAP.match(mismatch or "")
    if not m:
        return None
    return m["preset"], float(m["g"]), m["rest"].lstrip(",")


def is_gap_sweep(results: list[dict]) -> bool:
    """True when the results hold at least two gaps of one preset."""
    return len({p[1] for p in (parse_gap(r.get("mismatch", "")) for r in results) if p}) >= 2


def robust_share(run_dir: str) -> float | None:
    """Median over the runs that did not fall and their steps of ``|r| / |v|``: the robust input (22) against
    the whole inverse-dynamics input ``v = w - (k_d/eps) e2 - (k_p/eps^2) e1 + r`` it is part of.

    ``r`` is recovered from the recorded rollout (``info_v``, ``info_w``, the measured ``alpha`` and the
    profile ``alpha_d``) with the gains of the point's stored config. None without a rollout or a config.
    """
    from gpbal.analysis.sweep import point_config

    cfg, npz = point_config(run_dir), os.path.join(run_dir, "rollouts.npz")
    if cfg is None or not os.path.exists(npz):
        return None
    k_p, k_d, eps = (float(cfg.controller.mpc[k]) for k in ("k_p", "k_d", "eps"))
    with np.load(npz) as z:
        if "info_v" not in z.files or "info_w" not in z.files:
            return None
        ok = ~z["failed"].astype(bool)
        n = z["info_v"].shape[-1]
        e = z["measured"][ok][..., -2 * n:] - z["alpha_d"][ok]
        v = z["info_v"][ok]
        r = v - (z["info_w"][ok] - (k_d / eps) * e[..., n:] - (k_p / eps**2) * e[..., :n])
    nr, nv = np.linalg.norm(r, axis=-1), np.linalg.norm(v, axis=-1)
    return float(np.median(nr / np.maximum(nv, 1e-12))) if nr.size else None


def gap_rows(results: list[dict]) -> list[dict]:
    """One row per (robot, trajectory, other axes, controller, g): falls and the RMSE distributions.

    Replicates of a point (e.g. two seeds run as separate jobs) are pooled."""
    pooled: dict[tuple, dict] = {}
    for r in results:
        parsed = parse_gap(r.get("mismatch", ""))
        if parsed is None:
            continue
        preset, g, axes = parsed
        key = (r["robot"], r["trajectory"], preset, axes, r["controller"], g)
        th, al = list(r["metrics"])[:2]  # the robot's theta and alpha metrics come first (gpbal.metrics)
        slot = pooled.setdefault(key, {"th": th, "al": al, "runs": 0, "falls": 0, "v_th": [], "v_al": [],
                                       "r_share": []})
        if r.get("_robust_share") is not None:
            slot["r_share"].append(r["_robust_share"])
        ok = ~np.asarray(r["per_run"]["failed"], dtype=bool)
        slot["runs"] += int(r["n_runs"])
        slot["falls"] += int(r["n_failed"])
        slot["v_th"].append(np.asarray(r["per_run"][th], dtype=float)[ok])
        slot["v_al"].append(np.asarray(r["per_run"][al], dtype=float)[ok])
    rows = []
    for (robot, traj, preset, axes, ctrl, g), s in pooled.items():
        dt, da = distribution(np.concatenate(s["v_th"])), distribution(np.concatenate(s["v_al"]))
        rows.append({"robot": robot, "trajectory": traj, "preset": preset, "axes": axes, "controller": ctrl,
                     "g": g, "runs": s["runs"], "falls": s["falls"], "theta_metric": s["th"],
                     "alpha_metric": s["al"], "robust_share": float(np.median(s["r_share"])) if s["r_share"] else None,
                     **{f"theta_{k}": v for k, v in dt.items()},
                     **{f"alpha_{k}": v for k, v in da.items()}})
    rank = {c: i for i, c in enumerate(ORDER)}
    return sorted(rows, key=lambda r: (r["robot"], r["trajectory"], r["axes"], rank.get(r["controller"], 9), r["g"]))


def overtake_gap(rows: list[dict], controller: str = "gpmpc", metric: str = "theta") -> float | None:
    """Smallest g from which ``controller``'s median stays below the EIC's (rows of one group); None if never."""
    med = {(r["controller"], r["g"]): r[f"{metric}_median"] for r in rows}
    gs = sorted({r["g"] for r in rows})
    below = [g for g in gs if med.get((controller, g)) is not None and med.get(("eic", g)) is not None
             and med[(controller, g)] < med[("eic", g)]]
    for g in below:
        if all(h in below for h in gs if h >= g and med.get(("eic", h)) is not None
               and med.get((controller, h)) is not None):
            return g
    return None


def degradation(rows: list[dict], controller: str, metric: str = "theta") -> tuple[float, float, float] | None:
    """``(g, median at g, that median / the median at g = 0)`` at the largest g where the controller still has
    a median (rows of one group; a point where every run fell has none).

    None when there is no g = 0 median or no later one."""
    pts = {r["g"]: r[f"{metric}_median"] for r in rows if r["controller"] == controller
           and r[f"{metric}_median"] is not None}
    later = [g for g in pts if g > 0]
    if 0.0 not in pts or not later or not pts[0.0] > 0:
        return None
    g = max(later)
    return g, pts[g], pts[g] / pts[0.0]


def fall_summary(rows: list[dict], controller: str) -> str:
    """``"g = 1.5: 64/64"``-style list of the gaps at which the controller fell (rows of one group); "" if none."""
    pts = sorted((r["g"], r["falls"], r["runs"]) for r in rows if r["controller"] == controller and r["falls"])
    return ", ".join(f"g = {g:g}: {f}/{n}" for g, f, n in pts)


def _groups(rows: list[dict]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault((r["robot"], r["trajectory"], r["preset"], r["axes"]), []).append(r)
    return out


def plot_gap(rows: list[dict], path: str, title: str = "") -> str:
    """RMSE (theta and alpha metrics) against g: median line, IQR band, one colour per controller."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ctrls = sorted({r["controller"] for r in rows}, key=lambda c: (ORDER.index(c) if c in ORDER else 9, c))
    for ax, metric in zip(axes, ("theta", "alpha"), strict=True):
        for i, c in enumerate(ctrls):
            pts = sorted((r for r in rows if r["controller"] == c and r[f"{metric}_median"] is not None),
                         key=lambda r: r["g"])
            if not pts:
                continue
            g = [r["g"] for r in pts]
            ax.plot(g, [r[f"{metric}_median"] for r in pts], "o-", color=f"C{i}", label=c)
            ax.fill_between(g, [r[f"{metric}_q25"] for r in pts], [r[f"{metric}_q75"] for r in pts],
                            color=f"C{i}", alpha=0.2)
            for r in pts:
                if r["falls"]:
                    ax.annotate(f"{r['falls']}/{r['runs']}", (r["g"], r[f"{metric}_median"]), fontsize=7,
                                color=f"C{i}", textcoords="offset points", xytext=(3, 3))
            # a point where every run fell has no median: an x on the top edge, so it is not silently absent
            for r in rows:
                if r["controller"] == c and r[f"{metric}_median"] is None and r["falls"]:
                    ax.plot(r["g"], 0.97, "x", color=f"C{i}", ms=8, mew=2, transform=ax.get_xaxis_transform())
                    ax.annotate(f"{r['falls']}/{r['runs']} fell", (r["g"], 0.97), xycoords=("data", "axes fraction"),
                                fontsize=7, color=f"C{i}", textcoords="offset points", xytext=(-40, -12))
        # the controllers' errors differ by orders of magnitude (EIC vs GP on alpha): a log axis shows both
        ax.set_yscale("log")
        ax.set_xlabel("model gap g (x the vendor gap)")
        ax.set_ylabel(rows[0][f"{metric}_metric"])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title + " (median, IQR band; falls annotated, x: every run fell)", fontsize=9)
    return _save(fig, path)


def _cell(r: dict, metric: str) -> str:
    if r[f"{metric}_median"] is None:
        return "—"
    return f"{r[f'{metric}_median']:.3g} [{r[f'{metric}_q25']:.3g}, {r[f'{metric}_q75']:.3g}]"


def mismatch_report(root: str, results: list[dict], figures: bool = True) -> str:
    """Write ``mismatch.md``, ``mismatch.csv`` (and ``fig_mismatch_*.png``) under ``root``; return the markdown."""
    for r in results:  # the robust term's share of v, where r (22) was on
        if (r.get("controller_info") or {}).get("robust") and "_dir" in r:
            r["_robust_share"] = robust_share(os.path.join(root, r["_dir"]))
    rows = gap_rows(results)
    md = ["\n## Model-gap sweep\n"]
    for (robot, traj, preset, axes), grp in sorted(_groups(rows).items()):
        label = f"{robot} / {traj} / {preset}" + (f" + {axes}" if axes else "")
        md += [f"\n### {label}\n", f"median [IQR] of {grp[0]['theta_metric']} and {grp[0]['alpha_metric']}; "
               "falls / runs\n", "| controller | g | falls | " + grp[0]["theta_metric"] + " | "
               + grp[0]["alpha_metric"] + " |", "|---|---|---|---|---|"]
        md += [f"| {r['controller']} | {r['g']:g} | {r['falls']}/{r['runs']} | {_cell(r, 'theta')} | "
               f"{_cell(r, 'alpha')} |" for r in grp]
        for c in sorted({r["controller"] for r in grp} - {"eic"}):
            g0 = overtake_gap(grp, c)
            md.append(f"\n{c} below the EIC ({grp[0]['theta_metric']} median) from g = "
                      f"{'never' if g0 is None else f'{g0:g}'} on.")
        for c in sorted({r["controller"] for r in grp}, key=lambda c: (ORDER.index(c) if c in ORDER else 9, c)):
            parts = []
            for metric in ("theta", "alpha"):
                d = degradation(grp, c, metric)
                if d is not None:
                    parts.append(f"{grp[0][metric + '_metric']} {d[1]:.3g} at g = {d[0]:g} ({d[2]:.2f}x g = 0)")
            shares = [(r["g"], r["robust_share"]) for r in grp
                      if r["controller"] == c and r["robust_share"] is not None]
            if shares:
                parts.append("median |r| / |v| " + ", ".join(f"{v:.2g} at g = {g:g}" for g, v in shares))
            falls = fall_summary(grp, c)
            if falls:
                parts.append(f"falls at {falls}")
            if parts:
                md.append(f"\n{c}: " + "; ".join(parts) + ".")
        if figures:
            name = re.sub(r"[^A-Za-z0-9_.=-]+", "_", f"fig_mismatch_{robot}_{traj}_{axes or preset}.png")
            plot_gap(grp, os.path.join(root, name), title=label)
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = "\n".join(md) + "\n"
    atomic_write(os.path.join(root, "mismatch.md"), lambda fh: fh.write(text.encode()))
    atomic_write(os.path.join(root, "mismatch.csv"), lambda fh: fh.write(buf.getvalue().encode()))
    return text
