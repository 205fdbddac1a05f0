"""Points of a sweep directory for the Theorem 1 / Fig. 10 analysis: each ``results.json`` with the values
that were swept (read from the point's ``run_config.yaml`` or ``.hydra/config.yaml``, not from directory
names), its per-run steady-state errors and, from ``rollouts.npz``, per-run Sigma_alpha and the
steady-window error samples.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from gpbal.analysis.hull import convex_hull, polygon_area
from gpbal.analysis.stats import distribution
from gpbal.data.closed_loop_settings import ADDED_FIELDS


@dataclass
class Point:
    """One evaluated configuration (one ``results.json``).

    Attributes:
        dir: its directory relative to the sweep root; results: the parsed ``results.json``.
        n_train: GP training-set size (None for controllers without GPs); nu: the MPC's variance weight (None
            without an MPC); split_seed: ``data.split_seed`` (which N samples were drawn); hypers: ``gp.hypers``
            (``fit`` by marginal likelihood, ``fixed`` from a reference GP); closed_loop: the share of closed-loop
            training data (``data.closed_loop.fraction``, 0: open-loop only); closed_loop_variant: its stencil
            and refit when not the step's first form (``"diff_half_width=10, hypers=first"``; empty otherwise).
        e_ss: ``B`` per-run steady-state error (SI) with falls set to ``+inf`` (a fall ranks worse than any
            steady error); failed: ``B`` bool.
        parts: ``{"e_ss_theta1": B, "e_ss_alpha1": B}`` the position parts of e_ss (the axes of Fig. 10(a)),
            falls ``+inf`` like ``e_ss``; empty for results without them.
        steady_fraction: the final fraction of each run that e_ss (and the contour samples) cover.
        sigma_runs: ``B x 2`` per-run (sum, count) of ||Sigma_alpha|| over the steps before a fall, or None
            without ``rollouts.npz``; samples: ``S x 2`` steady-window (||e_theta1||, ||e_alpha1||) of the
            runs that did not fall, robot units, or None.
    """

    dir: str
    results: dict
    n_train: int | None
    nu: float | None
    split_seed: int | None
    e_ss: np.ndarray
    failed: np.ndarray
    steady_fraction: float = 0.25
    parts: dict[str, np.ndarray] = field(default_factory=dict)
    sigma_runs: np.ndarray | None = None
    samples: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)
    hypers: str = "fit"
    nu_term: str = "raw/step"
    closed_loop: float = 0.0
    closed_loop_variant: str = ""

    @property
    def arm(self) -> str:
        """What separates experiments that share (robot, mismatch, trajectory) but are never replicates: the
        hyper-parameter arm, the form of the nu-term (``controller.mpc.nu_scale/nu_horizon``) and the share of
        closed-loop training data."""
        parts = [f"gp.hypers={self.hypers}"] if self.hypers != "fit" else []
        parts += [f"nu term {self.nu_term}"] if self.nu_term != "raw/step" else []
        variant = f" ({self.closed_loop_variant})" if self.closed_loop_variant else ""
        parts += [f"closed-loop data {self.closed_loop:g}{variant}"] if self.closed_loop else []
        return ", ".join(parts)

    @property
    def is_gp(self) -> bool:
        return self.n_train is not None

    @property
    def group(self) -> tuple[str, str, str]:
        r = self.results
        return r["robot"], r.get("mismatch", "none"), r["trajectory"]


def point_config(path: str):
    """The config that produced the point in directory ``path``: its ``run_config.yaml`` (resolved, effective
    seeds; written with the results) if present, else Hydra's ``.hydra/config.yaml``, else None."""
    from omegaconf import OmegaConf

    for name in ("run_config.yaml", os.path.join(".hydra", "config.yaml")):
        if os.path.exists(os.path.join(path, name)):
            return OmegaConf.load(os.path.join(path, name))
    return None


def _select(cfg, key: str):
    from omegaconf import OmegaConf

    return OmegaConf.select(cfg, key, default=None, throw_on_missing=False)


def _floats(values: list) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)  # JSON null is a NaN


def steady_samples(z, steady_fraction: float, scales: tuple[float, float]) -> np.ndarray:
    """``S x 2`` steady-window (||e_theta1||, ||e_alpha1||), robot units, runs that did not fall.

    Args:
        z: ``rollouts.npz`` arrays: ``t`` (T), ``state`` (B x T x (2m+2n)), ``reference`` (B x T x 2m),
            ``alpha_d`` (B x T x 2n), ``failed`` (B); steady_fraction: as in :mod:`gpbal.metrics`;
        scales: (theta, alpha) metric scales (e.g. rad -> deg).
    """
    m, n = z["reference"].shape[-1] // 2, z["alpha_d"].shape[-1] // 2  # dims from shapes: no robot needed
    T = z["t"].size
    k0 = int(round((1 - steady_fraction) * T))  # the same window as metrics.per_run_metrics
    ok = ~np.asarray(z["failed"], dtype=bool)
    st = z["state"][ok, k0:]
    e_th = np.linalg.norm(st[..., :m] - z["reference"][ok, k0:, :m], axis=-1)
    e_al = np.linalg.norm(st[..., 2 * m : 2 * m + n] - z["alpha_d"][ok, k0:, :n], axis=-1)
    return np.stack([scales[0] * e_th.ravel(), scales[1] * e_al.ravel()], axis=-1)


def sigma_per_run(z) -> np.ndarray | None:
    """``B x 2`` (sum, count) of the per-step ||Sigma_alpha|| (largest output variance) before each run's fall;
    pooled over runs it is ``results.json`` ``mpc.sigma_alpha.mean``. None without ``info_sigma_alpha``."""
    if "info_sigma_alpha" not in z:
        return None
    t, fall = z["t"], np.where(np.isnan(z["fail_time"]), np.inf, z["fail_time"])
    valid = t[None, :] < fall[:, None]
    s = z["info_sigma_alpha"].reshape(*valid.shape, -1).max(-1)
    return np.stack([np.where(valid, s, 0.0).sum(1), valid.sum(1)], axis=-1).astype(float)


def load_point(root: str, res: dict, scales: tuple[float, float] | None = None) -> Point:
    """A :class:`Point` from a result (``res["_dir"]`` relative to ``root``) and the files beside it."""
    path = os.path.join(root, res["_dir"])
    cfg = point_config(path)
    info = res.get("controller_info") or {}
    notes = []
    n_train = info.get("n_train")  # present exactly when the controller's model is a trained GP
    nu = (info.get("mpc") or {}).get("nu")  # the pipeline records it in controller_info
    if nu is None and cfg is not None:
        nu = _select(cfg, "controller.mpc.nu")
    if n_train is not None and cfg is not None:
        want = _select(cfg, "data.n_train")
        if want is not None and int(want) != int(n_train):  # checkpoint=PATH: the GP's own N is the truth
            notes.append(f"{res['_dir']}: data.n_train={want} but its GP was trained on {n_train} points")
    if n_train is not None and nu is None:
        notes.append(f"{res['_dir']}: no run_config.yaml or .hydra/config.yaml: nu unknown")
    pr = res["per_run"]
    failed = np.asarray(pr["failed"], dtype=bool)
    e_ss = np.where(failed, np.inf, _floats(pr["e_ss"]))
    parts = {k: np.where(failed, np.inf, _floats(pr[k])) for k in ("e_ss_theta1", "e_ss_alpha1") if k in pr}
    frac = res.get("steady_fraction", _select(cfg, "eval.steady_fraction") if cfg is not None else None)
    p = Point(dir=res["_dir"], results=res, n_train=None if n_train is None else int(n_train),
              nu=None if nu is None else float(nu),
              split_seed=(info.get("data") or {}).get(
                  "split_seed", _select(cfg, "data.split_seed") if cfg is not None and n_train is not None else None),
              e_ss=e_ss, failed=failed, parts=parts, steady_fraction=float(frac) if frac is not None else 0.25,
              notes=notes, hypers=str((info.get("data") or {}).get("hypers", "fit")),
              closed_loop=float((info.get("data") or {}).get("closed_loop_fraction", 0.0)),
              closed_loop_variant=_closed_loop_variant(info.get("data") or {}),
              nu_term="/".join(str((info.get("mpc") or {}).get(k) or (_select(cfg, f"controller.mpc.{k}") if cfg
                                                                        is not None else None) or d)
                               for k, d in (("nu_scale", "raw"), ("nu_horizon", "step"))))
    npz = os.path.join(path, "rollouts.npz")
    if os.path.exists(npz):
        with np.load(npz) as z:
            p.sigma_runs = sigma_per_run(z)
            if scales is not None:
                p.samples = steady_samples(z, p.steady_fraction, scales)
    return p


def _closed_loop_variant(data: dict) -> str:
    """``"diff_half_width=10, hypers=first"``: the closed-loop fields a checkpoint records (``trained_on``)."""
    return ", ".join(f"{k}={data[f'closed_loop_{k}']}" for k in ADDED_FIELDS if f"closed_loop_{k}" in data)


def is_theorem1_sweep(points: list[Point]) -> bool:
    """True when the GP points of some (robot, mismatch, trajectory) group differ in N and/or nu."""
    groups: dict[tuple, set] = {}
    for p in points:
        if p.is_gp:
            groups.setdefault(p.group, set()).add((p.n_train, p.nu))
    return any(len(v) > 1 for v in groups.values())


def _finite(v) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def point_row(p: Point) -> dict:
    """The flat per-point summary (one CSV row): e_ss distribution over the runs that did not fall, falls,
    RMSEs, mean ||Sigma_alpha||, the Theorem 1 bound and the fraction of *all* runs within it (a fall counts
    as outside: its error is unbounded)."""
    r = p.results
    ok = ~p.failed
    row = {"dir": p.dir, "robot": r["robot"], "mismatch": r.get("mismatch", "none"), "trajectory": r["trajectory"],
           "controller": r["controller"], "n_train": p.n_train, "nu": p.nu, "split_seed": p.split_seed,
           "runs": int(p.failed.size), "falls": int(p.failed.sum())}
    d = distribution(p.e_ss[ok])
    row.update({f"e_ss_{k}": d[k] for k in ("median", "q25", "q75", "iqr", "p95")})
    for part in ("e_ss_theta1", "e_ss_alpha1"):
        vals = r["per_run"].get(part)
        row[f"{part}_median"] = distribution(_floats(vals)[ok])["median"] if vals is not None else None
    for key in [k for k in r["metrics"] if k.startswith("rmse_")]:
        row[key] = _finite(r["metrics"][key].get("mean"))
        row[f"{key}_std"] = _finite(r["metrics"][key].get("std"))
    sig = ((r.get("mpc") or {}).get("sigma_alpha") or {}).get("mean")
    row["sigma_alpha_mean"] = _finite(sig)
    cost = ((r.get("mpc") or {}).get("mpc_cost") or {}).get("median")
    # nu ||Sigma_alpha|| against the MPC cost: the scale of the nu-term that transfers between set-ups
    row["nu_sigma_over_cost"] = _finite(p.nu * sig / cost) if None not in (p.nu, sig, cost) and cost else None
    th = r.get("theorem1") or {}
    bound = _finite(th.get("e_ss_bound"))
    row["e_ss_bound"] = bound
    row["condition_46_holds"] = th.get("condition_46_holds")
    row["within_bound"] = float(np.mean(p.e_ss <= bound)) if bound is not None else None
    row["within_bound_reported"] = th.get("fraction_within_bound")
    row["gp_error_alpha_max"] = _finite((th.get("gp_error_bound_alpha") or {}).get("max"))
    row["gp_error_theta_max"] = _finite((th.get("gp_error_bound_theta") or {}).get("max"))
    row["theorem1_error"] = th.get("error")
    row["gp_modes"] = mode_pattern((r.get("controller_info") or {}).get("gp_modes"))
    if p.samples is not None:
        row["contour_area"] = polygon_area(convex_hull(p.samples))
    return row


def mode_pattern(gp_modes: dict | None) -> str | None:
    """``TrainedGP.input_modes`` of every GP as one string of on (1) / off (0) inputs in kernel order, GPs joined by
    ``/`` and outputs by ``,``: ``"theta 0101 / alpha 1111"`` is gp_theta with its 1st and 3rd inputs off, gp_alpha
    all on; None for a controller without GPs. Which mode a fit chose is what the tracking error follows (fig10a)."""
    if not gp_modes:
        return None

    def bits(inputs: dict) -> str:
        return "".join("1" if mode == "on" else "0" for mode in inputs.values())

    return " / ".join(f"{name.removeprefix('gp_')} {','.join(bits(ins) for ins in outs.values())}"
                      for name, outs in gp_modes.items())
