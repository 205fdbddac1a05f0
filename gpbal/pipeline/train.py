"""``train.py``: collect (or load) the data pool, split it by swing/trial, fit gp_alpha and gp_theta by marginal
likelihood, score them on held-out segments and write ``gp.ckpt`` + ``train_metrics.json``."""

from __future__ import annotations

import logging
import os

import torch
from omegaconf import DictConfig, OmegaConf

from gpbal.config.schema import validate
from gpbal.data.dataset import Dataset
from gpbal.gp import GPFitSettings, TrainedGP, data_hash, fit_gp, save_gp_checkpoint
from gpbal.io import write_json
from gpbal.pipeline.common import build_robot, build_tracker, collect_or_load, lightning_logger
from gpbal.robots.base import Robot

log = logging.getLogger(__name__)


def gp_training_arrays(robot: Robot, ds: Dataset, inputs: list[str], frame_name: str,
                       drop_constant: bool = True) -> dict[str, tuple]:
    """``{"gp_alpha": (x, y, in_names, out_names), "gp_theta": ...}`` for a dataset, in the chosen frame."""
    frame = robot.input_frame(frame_name)
    z = torch.as_tensor(ds.x)
    y_theta = torch.as_tensor(ds.y_theta)
    if frame is not None:
        y_theta = frame.theta_to_frame(z, y_theta)
        z = frame.to_frame(z)
    missing = [c for c in inputs if c not in ds.x_names]
    if missing:
        raise ValueError(f"robot.gp_inputs names unknown column(s) {missing}; the data has {ds.x_names}")
    x = z[:, [ds.x_names.index(c) for c in inputs]]
    # A symmetry frame can make a column constant (the heading frame's lateral velocity is 0): drop it,
    # since a GP cannot learn a lengthscale for an input that never varies.
    keep = [j for j in range(x.shape[1])
            if not drop_constant or float(x[:, j].std()) > 1e-9 * (1.0 + float(x[:, j].abs().mean()))]
    if len(keep) < len(inputs):
        log.info("dropping constant GP input(s) %s in frame %r", [inputs[j] for j in range(len(inputs))
                                                                  if j not in keep], frame_name)
    inputs, x = [inputs[j] for j in keep], x[:, keep]
    return {
        "gp_alpha": (x, torch.as_tensor(ds.y_alpha), list(inputs), list(ds.y_alpha_names)),
        "gp_theta": (x, y_theta, list(inputs), list(ds.y_theta_names)),
    }


def with_hypers_of(x: torch.Tensor, y: torch.Tensor, input_names: list[str], output_names: list[str],
                   reference: TrainedGP) -> TrainedGP:
    """A GP on ``x`` (``N x d``), ``y`` (``N x p``) with ``reference``'s raw-unit hyper-parameters (no fit)."""
    if reference.input_names != list(input_names) or reference.output_names != list(output_names):
        raise ValueError(f"reference GP {reference.name} has inputs {reference.input_names} -> "
                         f"{reference.output_names}, not {list(input_names)} -> {list(output_names)}")
    k = reference.kernel_params()
    ls = torch.tensor([[k[o]["lengthscale"][i] for i in input_names] for o in output_names])
    return TrainedGP.from_hyperparameters(
        x, y, input_names, output_names, ls, torch.tensor([k[o]["outputscale"] for o in output_names]),
        torch.tensor([k[o]["noise"] for o in output_names]), name=reference.name,
        noise_lower_bound=reference.noise_lower_bound)


def fit_models(cfg: DictConfig, robot: Robot, ds: Dataset, logger=None,
               reference: dict[str, TrainedGP] | None = None) -> tuple[dict[str, TrainedGP], dict]:
    """Split ``ds`` (``data.n_train`` / ``data.n_test`` by segment), fit both GPs, score them held out.

    With ``reference`` (``gp.hypers=fixed``) each GP takes the reference GP's hyper-parameters instead of a fit.
    Returns the GPs and a metrics dict ``{gp_name: {"heldout": {...}, "kernel": {...}, "fit_seconds": s,
    "modes": which inputs each kernel uses, "restarts": the screened starts}}``.
    """
    settings = GPFitSettings.from_dict(OmegaConf.to_container(cfg.gp.fit, resolve=True))
    inputs = list(cfg.robot.gp_inputs) or ds.x_names
    train, test = ds.split(int(cfg.data.n_train), int(cfg.data.n_test), seed=int(cfg.data.split_seed))
    tr = gp_training_arrays(robot, train, inputs, cfg.gp.frame)
    te = gp_training_arrays(robot, test, tr["gp_alpha"][2], cfg.gp.frame, drop_constant=False)
    gps, metrics = {}, {}
    for name, (x, y, in_names, out_names) in tr.items():
        if reference is not None:
            log.info("conditioning %s on %d points with the reference GP's hyper-parameters", name, x.shape[0])
            gp = with_hypers_of(x, y, in_names, out_names, reference[name])
        else:
            log.info("fitting %s on %d points, inputs %s", name, x.shape[0], in_names)
            gp = fit_gp(x, y, in_names, out_names, settings=settings, logger=logger, name=name)
        gps[name] = gp
        metrics[name] = {
            "heldout": gp.score(te[name][0], te[name][1]),
            "kernel": gp.kernel_params(),
            "fit_seconds": gp.fit_seconds,
            "n_train": int(x.shape[0]),
            "final_mll_per_datum": gp.mll_history[-1] if gp.mll_history else None,
            "modes": gp.input_modes(),
            "restarts": gp.restarts,
        }
        log.info("%s kernel inputs: %s", name, gp.input_modes())
        for out, sc in metrics[name]["heldout"].items():
            log.info("%s/%s held out: R2 %.4f, RMSE %.4g, NLL %.3f, 2-sigma coverage %.3f, fit %.1f s",
                     name, out, sc["r2"], sc["rmse"], sc["nll"], sc["coverage_2sigma"], gp.fit_seconds)
    metrics["split"] = {"n_train": len(train), "n_test": len(test), "train_segments": train.n_segments,
                        "test_segments": test.n_segments, "inputs": tr["gp_alpha"][2], "frame": cfg.gp.frame}
    return gps, metrics


def checkpoint_config(cfg: DictConfig) -> dict:
    """The part of the config that determines the GPs (stored in, and hashed for, the checkpoint)."""
    return OmegaConf.to_container(OmegaConf.masked_copy(cfg, ["robot", "data", "gp", "sim"]), resolve=True)


def train_and_save(cfg: DictConfig, robot: Robot, ds: Dataset, path: str, logger=None,
                   reference: dict[str, TrainedGP] | None = None) -> tuple[dict, dict]:
    """Fit the GPs on ``ds`` and write the checkpoint to ``path``; returns ``(gps, metrics)``."""
    gps, metrics = fit_models(cfg, robot, ds, logger=logger, reference=reference)
    arrays = [gps["gp_alpha"].train_x.numpy(), gps["gp_alpha"].train_y.numpy(), gps["gp_theta"].train_y.numpy()]
    save_gp_checkpoint(path, gps, robot.name, checkpoint_config(cfg), data_hash(*arrays))
    return gps, metrics


def run_train(cfg: DictConfig, out_dir: str) -> dict:
    """Collect data for ``cfg.robot``, fit the GPs; write ``dataset.npz``, ``gp.ckpt``, ``train_metrics.json``."""
    torch.set_default_dtype(torch.float64)
    validate(cfg)
    robot = build_robot(cfg)
    robot.input_frame(cfg.gp.frame)  # fail on a frame this robot does not have, before any work
    tracker = build_tracker(cfg, out_dir, job_type="train")
    ds = collect_or_load(cfg, robot, out_dir)
    summary = ds.summary()
    log.info("data: %d samples, %d segments, mean segment %.2f s", summary["samples"], summary["segments"],
             summary["mean_segment_duration_s"])
    reference = None
    if cfg.gp.hypers == "fixed":
        from gpbal.gp import load_gp
        from gpbal.pipeline.controllers import reference_config, resolve_checkpoint  # it imports this module

        reference = load_gp(resolve_checkpoint(reference_config(cfg), robot), robot=robot.name)
    _, gp_metrics = train_and_save(cfg, robot, ds, os.path.join(out_dir, "gp.ckpt"),
                                   logger=lightning_logger(cfg, tracker, out_dir), reference=reference)
    metrics = {"robot": robot.name, "data": summary, **gp_metrics, "checkpoint": os.path.join(out_dir, "gp.ckpt")}
    write_json(os.path.join(out_dir, "train_metrics.json"), metrics)
    flat = {f"{g}/{o}/{k}": v for g in ("gp_alpha", "gp_theta") for o, sc in gp_metrics[g]["heldout"].items()
            for k, v in sc.items()}
    tracker.log_metrics({"data": {k: v for k, v in summary.items() if isinstance(v, (int, float))}, **flat})
    tracker.finish()
    return metrics

