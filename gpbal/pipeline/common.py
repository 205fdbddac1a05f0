"""Shared steps of the train / evaluate pipelines: build the typed objects from a validated config."""

from __future__ import annotations

import hashlib
import logging
import os
import re
from typing import Any

from omegaconf import DictConfig, OmegaConf

from gpbal.config.schema import GP_INPUT_FIELDS, validate
from gpbal.config.seeds import resolve_seeds
from gpbal.data.dataset import Dataset
from gpbal.experiment_log import Tracker, make_tracker
from gpbal.pipeline.nodes import build, build_mpc_settings, uses_gp_cache  # noqa: F401 (re-exported)
from gpbal.pipeline.output_dir import check_writable
from gpbal.robots import Robot, make_robot

log = logging.getLogger(__name__)


def prepare(cfg: DictConfig, out_dir: str) -> tuple[Any, dict]:
    """Before any work: fix the effective seeds in ``cfg`` (in place), validate it, seed torch's global RNG
    with the root seed and check that ``out_dir`` (and the GP cache, when used) can be written. Returns the
    typed config and the seeds."""
    import torch

    seeds = resolve_seeds(cfg)
    obj = validate(cfg)
    check_writable(out_dir, "hydra.run.dir")
    if uses_gp_cache(cfg):
        check_writable(cfg.paths.cache_dir, "paths.cache_dir")
    torch.set_default_dtype(torch.float64)
    torch.manual_seed(seeds["root"])
    return obj, seeds


def build_robot(cfg: DictConfig) -> Robot:
    """The robot of ``cfg.robot`` (name, mismatch preset and gap, nominal-parameter and plant overrides).

    A null ``gp.frame`` or ``robot.gp_inputs`` is set to the robot's own here, so the checkpoint config and
    the GP cache key record what the GPs are actually learned on.
    """
    robot = make_robot(cfg.robot.name, cfg.robot.mismatch, OmegaConf.to_container(cfg.robot.params),
                       gap=cfg.robot.get("gap"), plant=OmegaConf.to_container(cfg.robot.get("plant", {})))
    if cfg.get("gp") is not None and cfg.gp.frame is None:
        cfg.gp.frame = robot.gp_frame
    if cfg.robot.get("gp_inputs") is None:
        cfg.robot.gp_inputs = list(robot.gp_inputs)
    return robot


def gp_input_columns(cfg: DictConfig) -> list[str] | dict[str, list[str] | None] | None:
    """The GPs' input columns of ``cfg.robot`` as :func:`~gpbal.training.fit_control_gps` takes them: the
    shared ``robot.gp_inputs`` (``None``: the robot's own), or per GP when ``robot.gp_alpha_inputs`` /
    ``robot.gp_theta_inputs`` replace it for one of them."""
    shared = list(cfg.robot.get("gp_inputs") or []) or None
    own = {name: cfg.robot.get(field) for name, field in GP_INPUT_FIELDS.items()}
    if all(v is None for v in own.values()):
        return shared
    return {name: list(v) if v is not None else shared for name, v in own.items()}


def _snake(name: str) -> str:
    """``CompositeSine`` -> ``composite_sine``."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def sweep_group(experiment: str | None) -> str | None:
    """The W&B group of a Hydra sweep (``-m``): the experiment (or ``sweep``), the sweep directory's name and a
    short hash of its absolute path, e.g. ``table1-2026-12-21_23-40-01-3f9a1c``: every point of one sweep
    shares it, and two sweeps never do (a resumed sweep, same directory, keeps its group). None outside sweeps."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return None
    sweep_dir = os.path.abspath(str(HydraConfig.get().sweep.dir))
    digest = hashlib.sha256(sweep_dir.encode()).hexdigest()[:6]
    return f"{experiment or 'sweep'}-{os.path.basename(sweep_dir)}-{digest}"


def _job_number() -> int | None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        return int(HydraConfig.get().job.num)
    return None


def run_labels(cfg: DictConfig, job_type: str) -> tuple[str, list[str]]:
    """A readable run name and the tags (robot, controller, trajectory, ``mismatch=...``, experiment) of a run.

    Evaluate: ``furuta gpmpc composite_sine vendor_gap #3`` (the mismatch when not ``none``, the job number in
    a sweep); train: ``train furuta N=800``."""
    robot, mismatch = str(cfg.robot.name), str(cfg.robot.get("mismatch") or "none")
    tags = [robot, f"mismatch={mismatch}"]
    if job_type == "evaluate":
        controller = str(cfg.controller.get("name") or cfg.controller.get("_target_", "controller").rsplit(".", 1)[-1])
        trajectory = _snake(str(cfg.trajectory.get("_target_", "trajectory")).rsplit(".", 1)[-1])
        words = [robot, controller, trajectory] + ([mismatch] if mismatch != "none" else [])
        tags[1:1] = [controller, trajectory]
    else:
        words = ["train", robot, f"N={cfg.data.n_train}"] + ([mismatch] if mismatch != "none" else [])
        tags.insert(1, "train")
    if cfg.get("experiment"):
        tags.append(str(cfg.experiment))
    num = _job_number()
    if num is not None:
        words.append(f"#{num}")
    return " ".join(words), tags


def build_tracker(cfg: DictConfig, out_dir: str, job_type: str) -> Tracker:
    """Tracker for this run: one W&B group per sweep (:func:`sweep_group`; ``logger.group`` overrides it, single
    runs have none unless given), ``job_type`` train / evaluate, tags and a readable name (:func:`run_labels`,
    ``logger.tags`` appended, ``logger.name`` overrides)."""
    logger = cfg.logger
    name, tags = run_labels(cfg, job_type)
    tags += [str(t) for t in logger.tags if str(t) not in tags]
    group = logger.group or sweep_group(cfg.get("experiment"))
    config = OmegaConf.to_container(cfg, resolve=True)
    return make_tracker(logger.kind, out_dir, config, project=logger.project, mode=logger.mode, group=group,
                        name=logger.get("name") or name, tags=tags, job_type=job_type,
                        entity=logger.get("entity"), notes=logger.get("notes"))


def lightning_logger(cfg: DictConfig, tracker: Tracker, out_dir: str):
    """The Lightning logger matching ``logger.kind``: the tracker's own wandb run, a CSVLogger, or None."""
    kind = cfg.logger.kind
    if kind == "wandb":
        from pytorch_lightning.loggers import WandbLogger

        return WandbLogger(experiment=tracker.run)
    if kind == "csv":
        from pytorch_lightning.loggers import CSVLogger

        return CSVLogger(save_dir=out_dir, name="lightning")
    return None


def collect_or_load(cfg: DictConfig, robot: Robot, out_dir: str | None, progress: bool = True) -> Dataset:
    """The sample pool: ``data.path`` if given (checked to be for this robot), else collected by
    ``data.collector`` and, when ``out_dir`` is set, written to ``<out_dir>/dataset.npz``."""
    if cfg.data.path:
        ds = Dataset.load(cfg.data.path)
        if ds.robot != robot.name:
            raise ValueError(f"data.path={cfg.data.path} holds {ds.robot!r} data but robot={robot.name!r}")
        log.info("loaded %d samples from %s", len(ds), cfg.data.path)
        return ds
    collector = build(cfg.data.collector, "data.collector")
    ds = collector.collect(robot, seed=int(cfg.data.seed), progress=progress)
    if out_dir:
        ds.save(os.path.join(out_dir, "dataset.npz"))
    log.info("collected %d samples in %d segments", len(ds), ds.n_segments)
    return ds
