"""Whole-config checks run by :func:`gpbal.config.schema.validate` after the per-group schemas: no NaN or
infinite float anywhere, sane ranges for the settings whose bad values would run (slowly, or to a wrong
result) instead of failing, and a wandb key when the run is to be uploaded live. Nothing here imports torch."""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from typing import Any

from omegaconf import DictConfig, OmegaConf


def fit_settings_class() -> type:
    """``gpbal.gp.settings.GPFitSettings`` without running ``gpbal/gp/__init__`` (which imports torch and
    GPyTorch): the module is plain Python, and registering it under its own name lets the package reuse it,
    so a config error is reported before the heavy imports."""
    name = "gpbal.gp.settings"
    if name not in sys.modules:
        path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "gp", "settings.py")
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name].GPFitSettings


#: sane ranges checked before any work (a value outside is almost surely a typo or a unit slip)
MAX_CONTROL_PERIOD = 0.1  # s: the balance loops need >= 10 Hz (paper: 50 Hz)
MAX_HORIZON = 500  # MPC steps (paper: 27); the solve time grows with H, 1e5 steps never finishes
MAX_DELAY_S = 1.0  # s of actuation delay (the hardware preset: 0.02); no balance loop acts through more
MAX_NOISE_STD = 0.5  # rad or m of white position noise (2 encoder counts: 3e-3 rad); beyond it no sensor
#: position-noise settings (one std per measured position), each checked in [0, MAX_NOISE_STD]
NOISE_KEYS = ("sim.encoder.noise_std", "data.collector.position_noise_std")


def check_finite(node: Any, prefix: str = "") -> None:
    """Raise ``ValueError`` naming the first NaN or infinite float anywhere in a (resolved) config tree."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        name = f"{prefix}[{key}]" if isinstance(key, int) else f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{name}={value} is not a finite number")
        check_finite(value, name)


def has_wandb_key() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    netrc = os.environ.get("NETRC", os.path.join(os.path.expanduser("~"), ".netrc"))
    try:
        with open(netrc) as fh:
            return "api.wandb.ai" in fh.read()
    except OSError:
        return False


def check_robot_plant(robot: Any) -> None:
    """The plant settings of ``robot`` (a :class:`~gpbal.config.schema.RobotConfig`): a gap needs a preset to
    scale, and the actuation delay is a delay a balance loop can act through."""
    if robot.gap is not None:
        if not (math.isfinite(robot.gap) and robot.gap >= 0):
            raise ValueError(f"robot.gap must be a finite number >= 0, got {robot.gap}")
        if robot.mismatch == "none":
            raise ValueError(f"robot.gap={robot.gap} scales the mismatch preset's departure from the nominal "
                             "model, and robot.mismatch=none has none: pick a preset (e.g. robot.mismatch="
                             "vendor_gap) or drop robot.gap")
    for key, value in robot.plant.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ValueError(f"robot.plant.{key} must be a number, got {value!r}")
    delay = robot.plant.get("delay_s")
    if delay is not None and not 0 <= delay <= MAX_DELAY_S:
        raise ValueError(f"robot.plant.delay_s={delay:g} s is outside [0, {MAX_DELAY_S}] s (the hardware preset: "
                         "0.02 s, one control period)")


def check_noise(cfg: DictConfig) -> None:
    """Every position-noise std of :data:`NOISE_KEYS` in ``[0, MAX_NOISE_STD]``."""
    for key in NOISE_KEYS:
        value = OmegaConf.select(cfg, key, default=None)
        if value is None:
            continue
        values = list(value) if OmegaConf.is_list(value) or isinstance(value, (list, tuple)) else [value]
        for v in values:
            if not isinstance(v, (int, float)) or not 0 <= v <= MAX_NOISE_STD:
                raise ValueError(f"{key}={list(values)}: each entry must be in [0, {MAX_NOISE_STD}] (rad or m; "
                                 "2 counts of a 4096-count encoder are 0.0031 rad)")


def check_sensor(sim: Any) -> None:
    """``sim.encoder.*`` set away from its defaults while ``sim.sensor=ideal`` would do nothing: an error."""
    defaults = type(sim.encoder)()
    changed = sorted(k for k in vars(defaults) if getattr(sim.encoder, k) != getattr(defaults, k))
    if sim.sensor == "ideal" and changed:
        raise ValueError(f"sim.encoder.{changed[0]} is set but sim.sensor=ideal reads the exact state; use "
                         "sim.sensor=encoder (or sim=hardware) for the encoder pipeline")


def check_ranges(cfg: DictConfig, obj: Any) -> None:
    """Cross-field and range checks on a composed config ``cfg`` and its typed object ``obj``."""
    check_robot_plant(obj.robot)
    check_noise(cfg)
    from gpbal.config.closed_loop import check_closed_loop  # lazily, as the schema imports this module

    check_closed_loop(cfg)
    check_sensor(obj.sim)
    if obj.sim.dt > MAX_CONTROL_PERIOD:
        raise ValueError(f"sim.dt={obj.sim.dt} is a {1 / obj.sim.dt:.3g} Hz control loop; balance control needs "
                         f"sim.dt <= {MAX_CONTROL_PERIOD} (the paper: 0.02)")
    lg = obj.logger
    if lg.kind == "wandb" and lg.mode == "online" and not has_wandb_key():
        raise ValueError("logger.mode=online needs a wandb API key: run `wandb login` or set WANDB_API_KEY, "
                         "or keep logger.mode=offline (upload later with `wandb sync`)")
    if isinstance(cfg.get("eval"), DictConfig):
        if obj.eval.duration < 2 * obj.sim.dt:
            raise ValueError(f"eval.duration={obj.eval.duration} is shorter than two control periods")
        delay = obj.robot.plant.get("delay_s")
        if delay is not None and delay >= obj.eval.duration:
            raise ValueError(f"robot.plant.delay_s={delay:g} s is not shorter than eval.duration={obj.eval.duration} "
                             "s: no input would reach the plant")
        horizon = OmegaConf.select(cfg, "controller.mpc.horizon", default=None)
        if isinstance(horizon, int) and horizon > MAX_HORIZON:
            raise ValueError(f"controller.mpc.horizon={horizon} is a {horizon * obj.sim.dt:.3g} s preview at "
                             f"sim.dt={obj.sim.dt}; use <= {MAX_HORIZON} steps (the paper: 27)")
