"""The pipeline's GP checkpoints: what part of a config determines the GPs (:func:`checkpoint_config`,
:func:`cache_key`), fitting and writing them (:func:`train_and_save`), and finding the checkpoint an
evaluation uses (:func:`resolve_checkpoint`: given, cached, or trained now; :func:`reference_config` for
``gp.hypers=fixed``). Both entry points use it; it imports neither."""

from __future__ import annotations

import hashlib
import json
import logging
import os

from omegaconf import DictConfig, OmegaConf, open_dict

from gpbal.config.schema import GP_INPUT_FIELDS
from gpbal.config.seeds import effective_seeds
from gpbal.data.closed_loop_settings import ADDED_FIELDS, strip_if_off
from gpbal.data.dataset import Dataset
from gpbal.gp import GPFitSettings, TrainedGP, load_gp
from gpbal.gp.checkpoint import read_gp_checkpoint
from gpbal.io import file_lock, write_json
from gpbal.pipeline.closed_loop_data import closed_loop_record, fit_closed_loop
from gpbal.pipeline.common import collect_or_load, gp_input_columns
from gpbal.pipeline.output_dir import check_input_file
from gpbal.robots import robot_definition
from gpbal.robots.base import Robot
from gpbal.training import fit_control_gps, save_control_gps

log = logging.getLogger(__name__)


def fit_models(cfg: DictConfig, robot: Robot, ds: Dataset, logger=None,
               reference: dict[str, TrainedGP] | None = None) -> tuple[dict[str, TrainedGP], dict]:
    """:func:`~gpbal.training.fit_control_gps` with the values of ``cfg`` (data split, inputs, frame, fit);
    ``reference`` (``gp.hypers=fixed``): reuse those GPs' hyper-parameters instead of fitting."""
    settings = GPFitSettings.from_dict(OmegaConf.to_container(cfg.gp.fit, resolve=True))

    def fit(pool: Dataset, n_train: int, extra_train: Dataset | None = None,
            hypers_of: dict[str, TrainedGP] | None = None,
            extra_noise: str = "pool") -> tuple[dict[str, TrainedGP], dict]:
        return fit_control_gps(robot, pool, n_train, cfg.data.n_test, cfg.data.split_seed,
                               gp_input_columns(cfg), cfg.gp.frame, settings, logger,
                               reference=hypers_of if hypers_of is not None else reference, extra_train=extra_train,
                               extra_noise=extra_noise)

    if closed_loop_record(cfg) is not None:  # data.closed_loop: a first fit, its closed loop, the refit
        return fit_closed_loop(cfg, robot, ds, fit)
    return fit(ds, cfg.data.n_train)


def checkpoint_config(cfg: DictConfig) -> dict:
    """The part of the config that determines the GPs (stored in, and hashed for, the checkpoint)."""
    c = strip_if_off(OmegaConf.to_container(OmegaConf.masked_copy(cfg, ["robot", "data", "gp", "sim"]), resolve=True))
    record = closed_loop_record(cfg)
    if record is not None:  # the loop's controller, reference, sensor and spread shape the GPs too
        c["data"]["closed_loop"] = record
    return c


def train_and_save(cfg: DictConfig, robot: Robot, ds: Dataset, path: str, logger=None,
                   reference: dict[str, TrainedGP] | None = None, metrics_path: str | None = None) -> tuple[dict, dict]:
    """Fit the GPs on ``ds`` and write the checkpoint to ``path`` (atomically, and last: a file at ``path`` is a
    finished fit), the fit's metrics first to ``metrics_path`` when given; returns ``(gps, metrics)``."""
    gps, metrics = fit_models(cfg, robot, ds, logger=logger, reference=reference)
    if metrics_path:
        write_json(metrics_path, metrics)
    save_control_gps(path, gps, robot, cfg.gp.frame, checkpoint_config(cfg))
    return gps, metrics


def trained_on(source: dict) -> dict:
    """What the GPs of a control model were trained on, read from its checkpoint's stored config (not from the
    run's config, which ``checkpoint=PATH`` overrides): ``n_train`` (counted), ``seed``, ``split_seed``,
    ``fit_seed``, ``hypers``, ``fit_prior``, ``mode_starts``, ``screen_n`` (and ``closed_loop_fraction`` with
    closed-loop data, ``closed_loop_diff_half_width`` / ``closed_loop_hypers`` when set);
    ``source`` is the model's :attr:`~gpbal.control.models.GPControlModel.source`."""
    stored = read_gp_checkpoint(source["checkpoint"])["config"]
    data, gp = stored.get("data") or {}, stored.get("gp") or {}
    fit = gp.get("fit") or {}
    out = {"n_train": int(source["n_train"]), "seed": data.get("seed"), "split_seed": data.get("split_seed"),
           "fit_seed": fit.get("seed"), "hypers": str(gp.get("hypers", "fit")),
           # a checkpoint written before these fields existed was fitted by plain marginal likelihood
           "fit_prior": str(fit.get("prior", "none")), "mode_starts": bool(fit.get("mode_starts", False)),
           "screen_n": fit.get("screen_n")}
    if out["hypers"] == "fixed":
        out.update(reference_n_train=gp.get("reference_n_train"), reference_split_seed=gp.get("reference_split_seed"))
    closed = data.get("closed_loop") or {}
    if closed.get("fraction"):  # data.closed_loop: its own arm (only when on)
        out["closed_loop_fraction"] = float(closed["fraction"])
        # stored only when they differ from the step's first form (without_unset): then they make another arm
        out.update({f"closed_loop_{k}": closed[k] for k in ADDED_FIELDS if k in closed})
    return out


#: GPFitSettings fields whose default changed after cache keys were first written, at the value keys were written
#: under: a config at the new default keys the field, so a checkpoint cached under the old default is not reused
#: for a fit it did not make (and one with the old value spelt out keeps its key)
KEYED_FIT_DEFAULTS: dict[str, object] = {"restarts": 1, "mode_starts": False, "screen_n": None}


def _plain(value):
    """JSON-plain form (tuples as lists) so a config value and a dataclass default compare by value."""
    return json.loads(json.dumps(value))


def cache_key(cfg: DictConfig) -> str:
    """Hash of what determines the GPs: robot (plant, mismatch, inputs), data collection and GP settings.

    Evaluation-only robot fields (initial-condition spread, MPC weights) and display settings of the fit are
    left out so sweeps over them reuse one checkpoint. The seeds hashed are the effective ones, so a seed
    derived from the root and the same seed spelt out share a checkpoint, and different seeds never do.
    """
    c = checkpoint_config(cfg)
    seeds = effective_seeds(cfg)
    c["data"].update(seed=seeds["data"], split_seed=seeds["split"])
    c["gp"]["fit"]["seed"] = seeds["fit"]
    for k in ("x0_std", "mpc"):
        c["robot"].pop(k, None)
    for k in GP_INPUT_FIELDS.values():  # null or the shared columns: the key without the field
        if c["robot"].get(k) is None or c["robot"][k] == c["robot"].get("gp_inputs"):
            c["robot"].pop(k, None)
    for k, default in (("gap", None), ("plant", {})):  # at their defaults the plant is the preset's: same key
        if c["robot"].get(k, default) == default:
            c["robot"].pop(k, None)
    preset = c["robot"].get("mismatch", "none")
    if preset != "none":  # a preset by its values, not its name: a re-calibrated twin preset retrains its GPs
        c["robot"]["mismatch_values"] = robot_definition(c["robot"]["name"]).mismatch.get(preset)
    for k in ("progress_bar", "num_threads"):  # how the fit is shown / run, not what it produces
        c["gp"]["fit"].pop(k, None)
    # a field at its keyed default is left out (the seed, an effective value, stays): listing a default in
    # conf/gp/default.yaml or setting it on the command line gives the key the field's absence gives
    defaults = {**GPFitSettings().to_dict(), **KEYED_FIT_DEFAULTS}
    c["gp"]["fit"] = {k: v for k, v in c["gp"]["fit"].items()
                      if k == "seed" or k not in defaults or _plain(v) != _plain(defaults[k])}
    if c["gp"].get("hypers", "fit") == "fit":  # the reference GP only matters to gp.hypers=fixed
        c["gp"].pop("reference_n_train", None)
        c["gp"].pop("reference_split_seed", None)
    c["sim"] = {"plant_dt": c["sim"]["plant_dt"]}
    return hashlib.sha256(json.dumps(c, sort_keys=True).encode()).hexdigest()[:16]


def resolve_checkpoint(cfg: DictConfig, robot: Robot, n_train_key: str = "data.n_train") -> str:
    """``checkpoint=PATH`` if given; else a cached checkpoint for this data + GP config, trained if missing.

    ``n_train_key``: the key named when the pool is too small for ``data.n_train`` (checked before the fit)."""
    if cfg.get("checkpoint"):  # a train config has no checkpoint key (its gp.hypers=fixed reference comes here)
        check_input_file(cfg.checkpoint, "checkpoint")
        return cfg.checkpoint
    path = os.path.join(cfg.paths.cache_dir, f"{robot.name}-{cache_key(cfg)}", "gp.ckpt")
    if os.path.exists(path):
        log.info("reusing cached GPs %s", path)
        return path
    # sweep points sharing a cache key train it once: the first trains, the others wait, then reuse it
    with file_lock(path, f"another process is training {path}: waiting for it"):
        if os.path.exists(path):  # trained by the process that held the lock
            log.info("reusing cached GPs %s (trained while this run waited)", path)
            return path
        reference = reference_gps(cfg, robot) if cfg.gp.hypers == "fixed" else None
        log.info("no checkpoint given: training GPs into %s", path)
        ds = collect_or_load(cfg, robot, os.path.dirname(path))
        ds.split(int(cfg.data.n_train), int(cfg.data.n_test), int(cfg.data.split_seed), n_train_key=n_train_key)
        train_and_save(cfg, robot, ds, path, reference=reference,
                       metrics_path=os.path.join(os.path.dirname(path), "train_metrics.json"))
    return path


def reference_config(cfg: DictConfig) -> DictConfig:
    """The config of the reference GP whose hyper-parameters ``gp.hypers=fixed`` reuses: the same pool and GP
    settings, ``gp.reference_n_train`` points of draw ``gp.reference_split_seed``, fitted by marginal likelihood."""
    ref = cfg.copy()
    with open_dict(ref):
        ref.data.n_train, ref.data.split_seed = cfg.gp.reference_n_train, cfg.gp.reference_split_seed
        ref.gp.hypers = "fit"
        if "checkpoint" in ref:
            ref.checkpoint = None
    return ref


def reference_gps(cfg: DictConfig, robot: Robot) -> dict[str, TrainedGP]:
    """The reference GPs of ``gp.hypers=fixed`` (:func:`reference_config`), from the cache or trained now."""
    path = resolve_checkpoint(reference_config(cfg), robot, n_train_key="gp.reference_n_train")
    return load_gp(path, robot=robot.name)
