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


def check_ranges(cfg: DictConfig, obj: Any) -> None:
    """Cross-field and range checks on a composed config ``cfg`` and its typed object ``obj``."""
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
        horizon = OmegaConf.select(cfg, "controller.mpc.horizon", default=None)
        if isinstance(horizon, int) and horizon > MAX_HORIZON:
            raise ValueError(f"controller.mpc.horizon={horizon} is a {horizon * obj.sim.dt:.3g} s preview at "
                             f"sim.dt={obj.sim.dt}; use <= {MAX_HORIZON} steps (the paper: 27)")
