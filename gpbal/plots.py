"""Figures in the manner of the paper: Fig. 6 (one run: tracking, balance, errors, inputs), Fig. 7 (error mean
± std over runs), Fig. 8 (planar path and roll). Robot-agnostic: units come from the robot's metric scales."""

from __future__ import annotations

import os
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpbal.metrics import tracking_errors  # noqa: E402
from gpbal.robots.base import Robot  # noqa: E402
from gpbal.sim.engine import Rollout  # noqa: E402


def _unit(scale: float) -> str:
    return "deg" if abs(scale - 180 / np.pi) < 1e-9 else ("m" if scale == 1.0 else "")


def _save(fig, path: str) -> str:
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_single_run(robot: Robot, ro: Rollout, path: str, run: int = 0, label: str = "") -> str:
    """Fig. 6: (a) theta_1 vs theta_1d, (b) alpha_1 vs alpha_1d, (c) e_theta, (d) e_alpha, (e) u, (f) w or
    alpha_2d. Returns ``path``."""
    m, n, spec = robot.m, robot.n, robot.spec
    t = ro.t
    th_s, al_s = robot.theta_metric[1], robot.alpha_metric[1]
    e_th, e_al = tracking_errors(robot, ro)
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for i in range(m):
        ax[0, 0].plot(t, th_s * ro.state[run, :, i], label=f"{spec.theta1[i]}")
        ax[0, 0].plot(t, th_s * ro.reference[run, :, i], "--", label=f"{spec.theta1[i]} desired")
        ax[1, 0].plot(t, th_s * e_th[run, :, i], label=f"e_{spec.theta1[i]}")
    for i in range(n):
        ax[0, 1].plot(t, al_s * ro.state[run, :, 2 * m + i], label=spec.alpha1[i])
        ax[0, 1].plot(t, al_s * ro.alpha_d[run, :, i], "--", label=f"{spec.alpha1[i]} desired (alpha_1d)")
        ax[1, 1].plot(t, al_s * e_al[run, :, i], label=f"e_{spec.alpha1[i]}")
    for i, name in enumerate(spec.u_d + spec.u_f):
        ax[2, 0].plot(t, ro.u[run, :, i], label=name)
    if "w" in ro.info:
        ax[2, 1].plot(t, ro.info["w"][run].reshape(t.size, -1), label="MPC w")
        ax[2, 1].set_ylabel("w")
    else:
        ax[2, 1].plot(t, al_s * ro.alpha_d[run, :, n:], label="alpha_2d")
        ax[2, 1].set_ylabel(f"alpha_2d ({_unit(al_s)}/s)")
    ax[0, 0].set_ylabel(f"theta_1 ({_unit(th_s)})")
    ax[0, 1].set_ylabel(f"alpha_1 ({_unit(al_s)})")
    ax[1, 0].set_ylabel(f"e_theta ({_unit(th_s)})")
    ax[1, 1].set_ylabel(f"e_alpha ({_unit(al_s)})")
    ax[2, 0].set_ylabel("u")
    if not np.isnan(ro.fail_time[run]):
        for a in ax.flat:
            a.axvline(ro.fail_time[run], color="r", lw=0.8)
    for a in ax.flat:
        a.legend(fontsize=7, loc="upper right")
        a.grid(alpha=0.3)
    ax[2, 0].set_xlabel("t (s)")
    ax[2, 1].set_xlabel("t (s)")
    fig.suptitle(f"{robot.name} {label} run {run}" + (" (FELL)" if ro.failed[run] else ""))
    return _save(fig, path)


def plot_error_bands(robot: Robot, ro: Rollout, path: str, label: str = "") -> str:
    """Fig. 7: mean ± std over runs of ``||e_theta1||`` and ``||e_alpha1||`` (runs before their fall)."""
    m, n = robot.m, robot.n
    e_th, e_al = tracking_errors(robot, ro)
    valid = ro.valid_mask()
    th_s, al_s = robot.theta_metric[1], robot.alpha_metric[1]
    signed_th = e_th[..., 0] if m == 1 else np.linalg.norm(e_th[..., :m], axis=-1)
    signed_al = e_al[..., 0] if n == 1 else np.linalg.norm(e_al[..., :n], axis=-1)
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for a, e, scale, name in ((ax[0], signed_th, th_s, "e_theta"), (ax[1], signed_al, al_s, "e_alpha")):
        e = np.where(valid, scale * e, np.nan)
        with warnings.catch_warnings():  # instants after every run has fallen are all-NaN: plotted as gaps
            warnings.simplefilter("ignore", RuntimeWarning)
            mu, sd = np.nanmean(e, 0), np.nanstd(e, 0)
        a.plot(ro.t, mu, label=f"mean {name}")
        a.fill_between(ro.t, mu - sd, mu + sd, alpha=0.3, label="± std")
        a.set_ylabel(f"{name} ({_unit(scale)})")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    ax[1].set_xlabel("t (s)")
    fig.suptitle(f"{robot.name} {label}: {int((~ro.failed).sum())}/{ro.failed.size} runs without a fall")
    return _save(fig, path)


def plot_planar(robot: Robot, ro: Rollout, path: str, label: str = "") -> str:
    """Fig. 8 (m = 2): paths of all runs against the reference, and roll against its balance profile."""
    if robot.m != 2:
        raise ValueError("plot_planar needs a planar robot (m = 2)")
    al_s = robot.alpha_metric[1]
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    for b in range(ro.state.shape[0]):
        ax[0].plot(ro.state[b, :, 0], ro.state[b, :, 1], lw=0.8, alpha=0.7)
        ax[1].plot(ro.t, al_s * ro.state[b, :, 4], lw=0.8, alpha=0.7)
    ax[0].plot(ro.reference[0, :, 0], ro.reference[0, :, 1], "k--", lw=1.5, label="desired")
    ax[1].plot(ro.t, al_s * ro.alpha_d[0, :, 0], "k--", lw=1.5, label="balance profile (run 0)")
    ax[0].set_xlabel(f"{robot.spec.theta1[0]} (m)")
    ax[0].set_ylabel(f"{robot.spec.theta1[1]} (m)")
    ax[0].axis("equal")
    ax[1].set_xlabel("t (s)")
    ax[1].set_ylabel(f"{robot.spec.alpha1[0]} ({_unit(al_s)})")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"{robot.name} {label}")
    return _save(fig, path)


def plot_controller_comparison(robot: Robot, rollouts: dict[str, dict], path: str, title: str = "") -> str:
    """Fig. 7 / Fig. 9 across controllers: mean ± std over runs of the tracking and balance errors.

    Args:
        robot: the robot (dimensions, units).
        rollouts: ``{controller: npz-like dict}`` with ``t``, ``state``, ``reference``, ``alpha_d``, ``fail_time``.
        path: PNG to write. For a planar robot (m = 2) the x-axis is the reference's arc length (Fig. 9).
    """
    m, n = robot.m, robot.n
    th_s, al_s = robot.theta_metric[1], robot.alpha_metric[1]
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, z in rollouts.items():
        t, state, ref, ad = z["t"], z["state"], z["reference"], z["alpha_d"]
        fall = np.where(np.isnan(z["fail_time"]), np.inf, z["fail_time"])
        valid = t[None, :] < fall[:, None]
        e_th = state[..., :m] - ref[..., :m]
        e_al = state[..., 2 * m : 2 * m + n] - ad[..., :n]
        e_th = e_th[..., 0] if m == 1 else np.linalg.norm(e_th, axis=-1)
        e_al = e_al[..., 0] if n == 1 else np.linalg.norm(e_al, axis=-1)
        if m == 2:  # arc length of the reference path, as the paper's Fig. 9
            step = np.linalg.norm(np.diff(ref[0, :, :m], axis=0), axis=-1)
            x = np.concatenate([[0.0], np.cumsum(step)])
        else:
            x = t
        for a, e, scale in ((ax[0], e_th, th_s), (ax[1], e_al, al_s)):
            e = np.where(valid, scale * e, np.nan)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                mu, sd = np.nanmean(e, 0), np.nanstd(e, 0)
            a.plot(x, mu, label=f"{name} ({int(np.isfinite(fall).sum())} falls)")
            a.fill_between(x, mu - sd, mu + sd, alpha=0.25)
    ax[0].set_ylabel(f"{'||e_p||' if m == 2 else 'e_theta'} ({_unit(th_s)})")
    ax[1].set_ylabel(f"e_alpha ({_unit(al_s)})")
    ax[1].set_xlabel("arc length s (m)" if m == 2 else "t (s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def rollout_figures(robot: Robot, ro: Rollout, directory: str, label: str = "") -> dict[str, str]:
    """All figures for a rollout; returns ``{name: path}``."""
    figs = {
        "single_run": plot_single_run(robot, ro, os.path.join(directory, "fig_single_run.png"), label=label),
        "error_bands": plot_error_bands(robot, ro, os.path.join(directory, "fig_error_bands.png"), label=label),
    }
    if robot.m == 2:
        figs["planar"] = plot_planar(robot, ro, os.path.join(directory, "fig_planar.png"), label=label)
    return figs
