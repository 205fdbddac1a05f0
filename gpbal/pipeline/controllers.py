"""Build the configured controller (Hydra glue): EIC by ``instantiate``; the learning controller from a GP
checkpoint (given, cached, or trained now) or from the plant's analytic model (oracle)."""

from __future__ import annotations

import logging

from omegaconf import DictConfig, OmegaConf

from gpbal.control.base import Controller
from gpbal.control.learning import LearningController
from gpbal.control.models import ControlModel, GPControlModel, OracleControlModel
from gpbal.pipeline.checkpoint import resolve_checkpoint, trained_on
from gpbal.pipeline.common import build, build_mpc_settings
from gpbal.pipeline.output_dir import check_input_file
from gpbal.robots.base import Robot

log = logging.getLogger(__name__)


def is_learning(cfg: DictConfig) -> bool:
    return "mpc" in cfg.controller


def load_control_model(path: str, robot: Robot, variance: str = "lowrank", variance_tol: float = 1e-3,
                       mean: str = "reduced", mean_tol: float = 1e-5) -> tuple[ControlModel, dict]:
    """``(model, model.source)`` of :meth:`GPControlModel.from_checkpoint` (the benchmarks' entry point)."""
    model = GPControlModel.from_checkpoint(path, robot, variance, variance_tol, mean, mean_tol)
    return model, dict(model.source)


def warn_unused_checkpoint(cfg: DictConfig) -> None:
    """A GP checkpoint given to a controller without GPs: an error if missing, else a warning (not silent)."""
    if not cfg.checkpoint:
        return
    check_input_file(cfg.checkpoint, "checkpoint")
    log.warning("checkpoint=%s is ignored: controller=%s uses no GP", cfg.checkpoint, cfg.controller.get("name"))


def build_controller(cfg: DictConfig, robot: Robot) -> tuple[Controller, dict]:
    """The controller of ``cfg.controller`` and a dict describing what it was built from."""
    node = OmegaConf.to_container(cfg.controller, resolve=True)
    node.pop("name", None)
    if not is_learning(cfg) or cfg.controller.model == "oracle":
        warn_unused_checkpoint(cfg)
    if not is_learning(cfg):
        return build(OmegaConf.create(node), "controller"), {}
    settings = build_mpc_settings(cfg)
    if cfg.controller.model == "oracle":
        model, info = OracleControlModel(robot.plant), {"model": "oracle (plant's analytic model)"}
    else:
        model = GPControlModel.from_checkpoint(resolve_checkpoint(cfg, robot), robot, cfg.controller.variance,
                                               cfg.controller.variance_tol, cfg.controller.mean,
                                               cfg.controller.mean_tol)
        info = dict(model.source)
        if "lowrank" in info:
            log.info("low-rank GP variance: %s", info["lowrank"])
        if "reduced_mean" in info:
            log.info("reduced GP mean: %s", info["reduced_mean"])
    robust = None
    if cfg.controller.robust.enabled:
        from gpbal.theory.robust import robust_term_for

        if cfg.controller.model == "oracle":
            raise ValueError("controller.robust.enabled needs controller.model=gp")
        ga = model.trained["gp_alpha"]
        robust = robust_term_for(model, settings, cfg.controller.robust, robot, ga.train_x, ga.train_y)
        info["robust"] = {"beta": robust.beta, "c2": robust.c[2], "lambda_min_a_kappa": robust.lam,
                          "xi": robust.xi}
    # what the analysis of a sweep needs without the Hydra config beside it (gpbal.analysis)
    info["mpc"] = {"nu": settings.nu, "nu_scale": settings.nu_scale, "nu_horizon": settings.nu_horizon,
                   "horizon": settings.horizon, "max_iter": getattr(settings.solver, "max_iter", None)}
    if cfg.controller.model != "oracle":
        info["data"] = trained_on(info)  # the checkpoint's data and fit, which checkpoint=PATH sets
    return LearningController(model, settings, robust=robust), info
