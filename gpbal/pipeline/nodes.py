"""Config nodes to library objects, without torch: ``hydra.utils.instantiate`` with errors naming the node, the MPC
settings with their solver, and whether a run uses the GP cache. The config checks
(:mod:`gpbal.pipeline.precheck`) and the pipelines share them."""

from __future__ import annotations

import dataclasses
from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig

from gpbal.control.settings import MOVED, MPCSettings  # torch-free at import, as gpbal.control.solvers


def uses_gp_cache(cfg: DictConfig) -> bool:
    """Whether the run may train (or read) GPs in ``paths.cache_dir``: a GP controller without
    ``checkpoint=``, or training with ``gp.hypers=fixed`` (its reference GP is cached)."""
    controller = cfg.get("controller")
    if controller is not None:
        return "mpc" in controller and controller.get("model") != "oracle" and not cfg.get("checkpoint")
    return cfg.gp.hypers == "fixed"


def build(node: DictConfig, where: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate`` with errors that name the config node (a misspelt key or a bad value)."""
    try:
        return instantiate(node, **kwargs)
    except InstantiationException as err:
        cause = err.__cause__ or err
        raise ValueError(f"{where}: {cause}") from err
    except TypeError as err:
        raise ValueError(f"{where}: {err}") from err


def build_mpc_settings(cfg: DictConfig) -> MPCSettings:
    """``controller.mpc`` with its solver: ``controller.solver`` when a preset picked one (controller/solver=...),
    else the robot's (``robot.mpc.solver``); a key that moved out of ``controller.mpc`` is named with its new place."""
    moved = {k: MOVED[k] for k in cfg.controller.mpc if k in MOVED}
    if moved:
        raise ValueError("controller.mpc: moved keys " + "; ".join(f"{k} -> {v}" for k, v in moved.items()))
    where, node = ("controller.solver", cfg.controller.solver) if cfg.controller.get("solver") is not None else (
        "robot.mpc.solver", cfg.robot.mpc.solver)
    solver = build(node, where)
    settings = build(cfg.controller.mpc, "controller.mpc")  # its errors already name the node
    try:  # instantiate would turn a dataclass argument into a config node: the solver is set afterwards
        return dataclasses.replace(settings, solver=solver)
    except ValueError as err:  # the settings' checks against this solver
        raise ValueError(f"controller.mpc: {err}") from err
