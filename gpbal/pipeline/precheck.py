"""The config's values checked with the library's own torch-free definitions, before the heavy stack loads.

:func:`gpbal.config.schema.validate` checks what the schemas know. What the library knows (a robot's
parameters, mismatch presets, gap and plant overrides, its dimensions against ``robot.x0_std``, the sensor's,
the trajectory's and the data collector's, its GP frames and input columns, the MPC settings) is checked here with the
definitions the library's classes derive from: :mod:`gpbal.robots.definition` and the robots' ``*_params``
modules, :mod:`gpbal.trajectory_params`, :mod:`gpbal.data.collector_settings`, :mod:`gpbal.sim.sensor_settings`
and :mod:`gpbal.control.settings`. None of them imports torch, so a config mistake is reported about a second
after the command starts, not after torch (and GPyTorch, Lightning, wandb) load. A ``_target_`` outside the
library (a user's trajectory or collector) is built as it is, which may import torch.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

from omegaconf import DictConfig, OmegaConf

from gpbal.config.schema import GP_INPUT_FIELDS
from gpbal.pipeline.nodes import build, build_mpc_settings, uses_gp_cache
from gpbal.pipeline.output_dir import check_input_file, check_writable
from gpbal.robots import robot_definition
from gpbal.robots.definition import RobotDefinition
from gpbal.sim.sensor_settings import check_noise_std

#: library classes whose arguments a torch-free class checks: ``_target_`` -> that class, a base of the target
#: (one definition of each parameter and check), or None where the config schema checks every argument
TORCH_FREE: dict[str, str | None] = {
    **{f"gpbal.trajectories.{name}": f"gpbal.trajectory_params.{name}Params"
       for name in ("CompositeSine", "SquareWave", "StraightLine", "Sinusoid", "Circle")},
    "gpbal.data.collect.OpenLoopCollector": "gpbal.data.collector_settings.OpenLoopSettings",
    "gpbal.data.collect.TrackingTrialsCollector": "gpbal.data.collector_settings.TrackingTrialsSettings",
    "gpbal.control.eic.EICController": None,  # gpbal.config.schema.EICConfig
}


def _import(path: str) -> Any:
    module, name = path.rsplit(".", 1)
    return getattr(importlib.import_module(module), name)


def check_node(node: DictConfig, where: str) -> Any:
    """Build ``node`` (a ``_target_`` config node) with its torch-free class (:data:`TORCH_FREE`) where it has
    one, else as it is; ``ValueError`` naming ``where`` and the bad value. Returns what was built (None when the
    schema alone checks it)."""
    target = node.get("_target_")
    if target not in TORCH_FREE:
        return build(node, where)
    light = TORCH_FREE[target]
    if light is None:
        return None
    args = {**OmegaConf.to_container(node, resolve=True), "_target_": light}
    try:
        return build(OmegaConf.create(args), where)
    except ValueError as err:  # an unknown key: name the class the user configured, not its parameter base
        raise ValueError(str(err).replace(f"{_import(light).__qualname__}.__init__()",
                                          f"{target.rsplit('.', 1)[-1]}()")) from err


def _largest_gap(definition: RobotDefinition, cfg: DictConfig, hi: float) -> float:
    """The largest gap in ``[0, hi)`` whose plant is valid (the parameters are affine in the gap, so the valid
    gaps form an interval from 0)."""
    params = OmegaConf.to_container(cfg.robot.params)

    def valid(gap: float) -> bool:
        try:
            definition.parameters(cfg.robot.mismatch, params, gap=gap)
            return True
        except ValueError:
            return False

    lo = 0.0
    if math.isinf(hi) or hi > 1e12:
        hi = 1e12
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if valid(mid) else (lo, mid)
    return lo


def check_robot(cfg: DictConfig) -> RobotDefinition:
    """The plant of ``cfg.robot`` (parameters, mismatch preset, gap, plant overrides) as :func:`make_robot
    <gpbal.robots.make_robot>` would build it; returns the robot's definition."""
    definition = robot_definition(cfg.robot.name)
    try:
        definition.parameters(cfg.robot.mismatch, OmegaConf.to_container(cfg.robot.params), gap=cfg.robot.get("gap"),
                              plant=OmegaConf.to_container(cfg.robot.get("plant", {})))
    except ValueError as err:
        gap = cfg.robot.get("gap")
        if gap is None or gap <= 1:
            raise
        top = _largest_gap(definition, cfg, gap)
        raise ValueError(f"robot.gap={gap:g} is outside the range of mismatch={cfg.robot.mismatch}'s gap, "
                         f"[0, {top:.3g}] (beyond it the plant is not physical: {err})") from err
    return definition


def check_buildable(cfg: DictConfig) -> None:
    """Check the robot, GP frame, sensor, data collector (against the robot), trajectory, initial-state spread and
    controller settings of ``cfg`` (a validated train or evaluate config; not modified), that ``data.path`` and
    ``checkpoint`` exist, and that the GP cache directory is writable; raises ``ValueError`` naming the first bad
    value. Imports no torch for the library's own classes."""
    robot = check_robot(cfg)
    if cfg.get("gp") is not None and cfg.gp.frame is not None:
        robot.check_frame(cfg.gp.frame)
    for key in ("gp_inputs", *GP_INPUT_FIELDS.values()):
        if cfg.robot.get(key) is not None:
            robot.check_gp_inputs(list(cfg.robot[key]), f"robot.{key}")
    if cfg.sim.sensor == "encoder" and cfg.sim.encoder.noise_std is not None:
        check_noise_std(list(cfg.sim.encoder.noise_std), robot.m, robot.n)
    collector = check_node(cfg.data.collector, "data.collector")
    if cfg.data.path:
        check_input_file(cfg.data.path, "data.path")
    elif hasattr(collector, "check_robot"):
        try:
            collector.check_robot(robot.name, robot.m, robot.n)
        except ValueError as err:
            raise ValueError(f"data.collector: {err}") from err
    if cfg.get("trajectory") is not None:
        trajectory = check_node(cfg.trajectory, "trajectory")
        if trajectory is not None:
            trajectory.check_robot(robot.name, robot.m)
        if cfg.robot.get("x0_std") is not None:
            robot.check_x0_std(list(cfg.robot.x0_std))
    controller = cfg.get("controller")
    if controller is not None:
        if "mpc" in controller:
            build_mpc_settings(cfg).check_dimensions(robot.m, robot.n)
        else:
            node = OmegaConf.to_container(controller, resolve=True)
            node.pop("name", None)
            check_node(OmegaConf.create(node), "controller")
    if cfg.get("checkpoint"):
        check_input_file(cfg.checkpoint, "checkpoint")
    if uses_gp_cache(cfg):
        check_writable(cfg.paths.cache_dir, "paths.cache_dir")
