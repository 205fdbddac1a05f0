"""Robot registry. Adding a robot = a module here, its parameters module (``NAME_params.py``, holding its
:class:`~gpbal.robots.definition.RobotDefinition`), an entry in :data:`_REGISTRY` and ``conf/robot/NAME.yaml``
(+ a data config); no controller or engine code changes.

The registry itself imports nothing heavy: the config schema validates ``robot.name`` against :data:`ROBOTS`
and the config checks read :func:`robot_definition` before torch is imported; the robot classes (and ``Robot``,
``StateSpec``, ``DynamicsModel``) load on use.
"""

from __future__ import annotations

import importlib
from typing import Any

#: name -> (robot module, robot class, torch-free definition in the module ``<robot module>_params``)
_REGISTRY = {
    "furuta": ("gpbal.robots.furuta", "Furuta", "FURUTA"),
    "bikebot": ("gpbal.robots.bikebot", "Bikebot", "BIKEBOT"),
    "cartpole": ("gpbal.robots.cartpole", "CartPole", "CARTPOLE"),
}

#: names of the registered robots (the config schema validates ``robot.name`` against this)
ROBOTS: tuple[str, ...] = tuple(_REGISTRY)


def make_robot(name: str, mismatch: str = "none", params: dict | None = None, gap: float | None = None,
               plant: dict | None = None) -> Any:
    """Build robot ``name`` with plant mismatch preset ``mismatch`` and nominal-parameter overrides ``params``;
    ``gap`` scales the preset's departure from the nominal model and ``plant`` overrides plant-only parameters
    (see :meth:`Robot.scale_gap`; neither given: the preset as it is). Returns a :class:`Robot`."""
    if name not in _REGISTRY:
        raise ValueError(f"robot.name={name!r} unknown; choose from {sorted(_REGISTRY)}")
    module, cls, _ = _REGISTRY[name]
    robot = getattr(importlib.import_module(module), cls)(mismatch=mismatch, params=dict(params or {}))
    if gap is not None or plant:
        robot.scale_gap(1.0 if gap is None else gap, plant)
    return robot


def robot_definition(name: str) -> Any:
    """The :class:`~gpbal.robots.definition.RobotDefinition` of robot ``name`` (dimensions, parameter class,
    mismatch presets, GP frames), imported without torch."""
    if name not in _REGISTRY:
        raise ValueError(f"robot.name={name!r} unknown; choose from {sorted(_REGISTRY)}")
    module, _, definition = _REGISTRY[name]
    return getattr(importlib.import_module(f"{module}_params"), definition)


def __getattr__(name: str) -> Any:
    if name in ("DynamicsModel", "Robot", "StateSpec"):
        return getattr(importlib.import_module("gpbal.robots.base"), name)
    raise AttributeError(f"module 'gpbal.robots' has no attribute {name!r}")


__all__ = ["ROBOTS", "DynamicsModel", "Robot", "StateSpec", "make_robot", "robot_definition"]
