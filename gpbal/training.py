"""Learn the controller's two GPs from a :class:`~gpbal.data.dataset.Dataset`: gp_alpha (15) on
``y_alpha = u_d - alpha2_dot`` and gp_theta (24) on ``theta2_dot``, both on the inputs
``z = (theta, alpha, alpha2_dot, u_f)`` (a per-robot subset of columns, optionally one per GP and in a
symmetry frame).

:func:`fit_control_gps` splits the pool by segment (swing or trial), fits both GPs by marginal likelihood and
scores them on the held-out segments; :func:`save_control_gps` writes the checkpoint that
:meth:`GPControlModel.from_checkpoint <gpbal.control.models.GPControlModel.from_checkpoint>` reads back.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import torch
from tqdm.auto import tqdm

from gpbal.data.closed_loop_settings import NOISE
from gpbal.data.dataset import Dataset
from gpbal.gp import GPFitSettings, TrainedGP, data_hash, fit_gp, save_gp_checkpoint
from gpbal.gp.noise_groups import group_noise_scale
from gpbal.robots.base import Robot
from gpbal.robots.definition import check_gp_inputs
from gpbal.runtime import quiet_lightning

log = logging.getLogger(__name__)

__all__ = ["GP_NAMES", "fit_control_gps", "gp_training_arrays", "save_control_gps", "with_hypers_of"]

#: a held-out R2 below this gets a loud warning (the paper-size fits score > 0.9)
POOR_R2 = 0.5


#: the controller's two GPs, in the order they are fitted
GP_NAMES = ("gp_alpha", "gp_theta")


def gp_training_arrays(robot: Robot, ds: Dataset, inputs: list[str] | dict[str, list[str]], frame_name: str,
                       drop_constant: bool = True) -> dict[str, tuple]:
    """``{"gp_alpha": (x, y, in_names, out_names), "gp_theta": ...}`` for a dataset, in the chosen frame.

    ``inputs`` names the ``z`` columns of both GPs, or of each (``{"gp_alpha": [...], "gp_theta": [...]}``).
    ``x`` is ``N x d`` (the GP's columns of ``z``, minus any the frame makes constant), ``y`` is ``N x n``
    (gp_alpha) or ``N x m`` (gp_theta, rotated into the frame).
    """
    per_gp = inputs if isinstance(inputs, dict) else {name: inputs for name in GP_NAMES}
    frame = robot.input_frame(frame_name)
    z = torch.as_tensor(ds.x)
    y_theta = torch.as_tensor(ds.y_theta)
    if frame is not None:
        y_theta = frame.theta_to_frame(z, y_theta)
        z = frame.to_frame(z)
    out = {}
    for name in GP_NAMES:
        cols = list(per_gp[name])
        check_gp_inputs(cols, ds.x_names)
        x = z[:, [ds.x_names.index(c) for c in cols]]
        # A symmetry frame can make a column constant (the heading frame's lateral velocity is 0): drop it,
        # since a GP cannot learn a lengthscale for an input that never varies.
        keep = [j for j in range(x.shape[1])
                if not drop_constant or float(x[:, j].std()) > 1e-9 * (1.0 + float(x[:, j].abs().mean()))]
        if len(keep) < len(cols):
            log.info("%s: dropping constant GP input(s) %s in frame %r", name,
                     [c for j, c in enumerate(cols) if j not in keep], frame_name)
        y, y_names = ((torch.as_tensor(ds.y_alpha), ds.y_alpha_names) if name == "gp_alpha"
                      else (y_theta, ds.y_theta_names))
        out[name] = (x[:, keep], y, [cols[j] for j in keep], list(y_names))
    return out


def with_hypers_of(x: torch.Tensor, y: torch.Tensor, input_names: list[str], output_names: list[str],
                   reference: TrainedGP, noise_scale: torch.Tensor | None = None) -> TrainedGP:
    """A GP on ``x`` (``N x d``), ``y`` (``N x p``) with ``reference``'s raw-unit hyper-parameters (no fit);
    ``noise_scale`` (``p x N``): factors on the reference's noise variance per sample."""
    if reference.input_names != list(input_names) or reference.output_names != list(output_names):
        raise ValueError(f"reference GP {reference.name} has inputs {reference.input_names} -> "
                         f"{reference.output_names}, not {list(input_names)} -> {list(output_names)}")
    k = reference.kernel_params()
    ls = torch.tensor([[k[o]["lengthscale"][i] for i in input_names] for o in output_names])
    return TrainedGP.from_hyperparameters(
        x, y, input_names, output_names, ls, torch.tensor([k[o]["outputscale"] for o in output_names]),
        torch.tensor([k[o]["noise"] for o in output_names]), name=reference.name,
        noise_lower_bound=reference.noise_lower_bound, noise_scale=noise_scale)


def fit_control_gps(robot: Robot, ds: Dataset, n_train: int = 800, n_test: int = 400, split_seed: int = 0,
                    inputs: list[str] | dict[str, list[str] | None] | None = None, frame: str | None = None,
                    settings: GPFitSettings | None = None, logger: Any = None,
                    reference: dict[str, TrainedGP] | None = None,
                    progress: bool | None = None,
                    extra_train: Dataset | None = None,
                    extra_noise: str = "pool") -> tuple[dict[str, TrainedGP], dict]:
    """Split ``ds`` by segment, fit gp_alpha and gp_theta, score them on the held-out segments.

    Args:
        robot: the robot the data came from.
        ds: the sample pool.
        n_train, n_test: samples for fitting and for scoring (whole segments, drawn with ``split_seed``).
        inputs: GP input columns of both GPs, or of each (``{"gp_theta": [...]}``; a GP not named, or named
            with ``None``, gets the default); ``None``: the robot's own (``robot.gp_inputs``, else every column
            of ``z``).
        frame: symmetry frame; ``None``: the robot's own (``robot.gp_frame``).
        settings: fit settings (default :class:`GPFitSettings`).
        logger: optional Lightning logger for the fits.
        reference: GPs whose hyper-parameters are reused instead of a marginal-likelihood fit (each GP is then
            only conditioned on its data; ``gp.hypers=fixed``).
        progress: one bar over both fits (None: ``settings.progress_bar``); Lightning's own per-epoch bars and
            start-up lines are never shown.
        extra_train: samples added to the ``n_train`` of the split (the closed-loop data,
            :mod:`gpbal.data.closed_loop`); the held-out set is unchanged.
        extra_noise: ``"pool"``: the extra samples count with the GP's one noise level; ``"fit"`` (with
            ``reference`` and ``extra_train``): they get their own, one factor per output on the reference's
            noise variance by marginal likelihood with the kernel fixed
            (:func:`~gpbal.gp.noise_groups.group_noise_scale`).

    Returns:
        ``({"gp_alpha": TrainedGP, "gp_theta": TrainedGP}, metrics)``; ``metrics[name]`` holds the held-out
        scores, kernel parameters, fit time, the kernel's input modes and the screened restarts,
        ``metrics["split"]`` the split and the inputs used.
    """
    if extra_noise not in NOISE:
        raise ValueError(f"extra_noise must be one of {list(NOISE)}, got {extra_noise!r}")
    if extra_noise == "fit" and (reference is None or extra_train is None):
        raise ValueError("extra_noise='fit' gives the extra samples their own noise on a reference GP's kernel: "
                         "it needs both reference and extra_train")
    frame = robot.gp_frame if frame is None else frame
    settings = settings or GPFitSettings()
    default = list(robot.gp_inputs or ds.x_names)
    if isinstance(inputs, dict):
        unknown = sorted(set(inputs) - set(GP_NAMES))
        if unknown:
            raise ValueError(f"GP input columns given for unknown GP(s) {unknown}; the GPs are {list(GP_NAMES)}")
        inputs = {name: list(inputs.get(name) or default) for name in GP_NAMES}
    else:
        inputs = list(inputs or default)
    train, test = ds.split(int(n_train), int(n_test), seed=int(split_seed))
    if extra_train is not None:
        train = train.concat(extra_train)
    tr = gp_training_arrays(robot, train, inputs, frame)
    te = gp_training_arrays(robot, test, {name: arrays[2] for name, arrays in tr.items()}, frame,
                            drop_constant=False)
    gps, metrics = {}, {}
    show = settings.progress_bar if progress is None else progress
    quiet = dataclasses.replace(settings, progress_bar=False)
    bar = tqdm(total=len(tr), desc="fitting GPs", unit="GP", disable=not show or reference is not None, leave=False,
               bar_format="{desc}: {n_fmt}/{total_fmt} GPs |{bar}| [{elapsed}<{remaining}]")
    for name, (x, y, in_names, out_names) in tr.items():
        if reference is not None:
            log.info("conditioning %s on %d points with the reference GP's hyper-parameters", name, x.shape[0])
            gp = with_hypers_of(x, y, in_names, out_names, reference[name])
            if extra_noise == "fit":  # the extra samples are the last rows (train.concat(extra_train))
                group = torch.arange(x.shape[0]) >= x.shape[0] - len(extra_train)
                scale, groups = group_noise_scale(gp, group)
                gp = with_hypers_of(x, y, in_names, out_names, reference[name], noise_scale=scale)
                log.info("%s: the extra samples' noise std %s (the pool's %s)", name,
                         [f"{g['group_noise_std']:.3g}" for g in groups], [f"{g['noise_std']:.3g}" for g in groups])
        else:
            log.info("fitting %s on %d points, inputs %s", name, x.shape[0], in_names)
            bar.set_description_str(f"fitting {name}")
            with quiet_lightning():
                gp = fit_gp(x, y, in_names, out_names, settings=quiet, logger=logger, name=name)
            bar.update(1)
        gps[name] = gp
        metrics[name] = {
            "heldout": gp.score(te[name][0], te[name][1]),
            "kernel": gp.kernel_params(),
            "fit_seconds": gp.fit_seconds,
            "n_train": int(x.shape[0]),
            "final_mll_per_datum": gp.mll_history[-1] if gp.mll_history else None,
            "modes": gp.input_modes(),
            "restarts": gp.restarts,
            **({"noise_groups": groups} if extra_noise == "fit" else {}),
        }
        log.info("%s kernel inputs: %s", name, gp.input_modes())
        for out, sc in metrics[name]["heldout"].items():
            log.info("%s/%s held out: R2 %.4f, RMSE %.4g, NLL %.3f, 2-sigma coverage %.3f, fit %.1f s",
                     name, out, sc["r2"], sc["rmse"], sc["nll"], sc["coverage_2sigma"], gp.fit_seconds)
            if not sc["r2"] >= POOR_R2:  # NaN included
                log.warning("POOR GP FIT: %s/%s explains only R2 = %.3g of the held-out variance (< %.2g) with "
                            "%d training points; the controller built on it will be poor: raise data.n_train "
                            "or check the data", name, out, sc["r2"], POOR_R2, x.shape[0])
    bar.close()
    metrics["split"] = {"n_train": len(train), "n_test": len(test), "train_segments": train.n_segments,
                        "test_segments": test.n_segments, "inputs": tr["gp_alpha"][2],
                        "inputs_by_gp": {name: arrays[2] for name, arrays in tr.items()}, "frame": frame}
    return gps, metrics


def save_control_gps(path: str, gps: dict[str, TrainedGP], robot: Robot, frame: str | None = None,
                     config: dict | None = None) -> None:
    """Write the pair as a checkpoint for ``robot``; ``config`` (plain) is stored with it, and its ``gp.frame``
    is set to the frame the GPs were learned in (``None``: the robot's own) so the checkpoint reloads as fitted."""
    config = dict(config or {})
    config["gp"] = {**(config.get("gp") or {}), "frame": robot.gp_frame if frame is None else frame}
    arrays = [gps["gp_alpha"].train_x.numpy(), gps["gp_alpha"].train_y.numpy(), gps["gp_theta"].train_y.numpy()]
    if gps["gp_theta"].input_names != gps["gp_alpha"].input_names:  # each GP on its own columns: hash both
        arrays.append(gps["gp_theta"].train_x.numpy())
    save_gp_checkpoint(path, gps, robot.name, config, data_hash(*arrays))
