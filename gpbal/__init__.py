"""gpbal: Gaussian-process-based control of underactuated balance robots.

Implements Chen, Yi & Song, "Gaussian-Process-Based Control of Underactuated Balance Robots With
Guaranteed Performance" as a batched PyTorch codebase. The names below are the Python API (README.md,
"Python"); they are imported on first use, so ``import gpbal`` stays light.

- robots: :func:`make_robot`; trajectories :class:`CompositeSine`, :class:`SquareWave`,
  :class:`StraightLine`, :class:`Sinusoid`, :class:`Circle`;
- data and GPs: :class:`OpenLoopCollector`, :class:`TrackingTrialsCollector`, :func:`fit_control_gps`,
  :func:`save_control_gps`, :func:`fit` (one GP), :class:`GPFitSettings`, :func:`load_gp`;
- control: :class:`EICController`, :class:`GPControlModel` (``from_checkpoint``), :class:`OracleControlModel`,
  :class:`LearningController`, :class:`MPCSettings` (extends :class:`CostWeights`), the solvers
  :class:`GaussNewton` and :class:`LBFGS`;
- closed loop: :func:`initial_states`, :func:`simulate`, :func:`per_run_metrics`, :func:`aggregate`.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any

try:
    __version__ = metadata.version("gpbal")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"

_EXPORTS = {
    "make_robot": "gpbal.robots",
    "CompositeSine": "gpbal.trajectories",
    "SquareWave": "gpbal.trajectories",
    "StraightLine": "gpbal.trajectories",
    "Sinusoid": "gpbal.trajectories",
    "Circle": "gpbal.trajectories",
    "OpenLoopCollector": "gpbal.data.collect",
    "TrackingTrialsCollector": "gpbal.data.collect",
    "fit_control_gps": "gpbal.training",
    "save_control_gps": "gpbal.training",
    "GPFitSettings": "gpbal.gp.settings",
    "load_gp": "gpbal.gp.checkpoint",
    "EICController": "gpbal.control.eic",
    "GPControlModel": "gpbal.control.models",
    "OracleControlModel": "gpbal.control.models",
    "LearningController": "gpbal.control.learning",
    "MPCSettings": "gpbal.control.mpc",
    "CostWeights": "gpbal.control.settings",
    "GaussNewton": "gpbal.control.solvers",
    "LBFGS": "gpbal.control.solvers",
    "initial_states": "gpbal.sim.initial",
    "simulate": "gpbal.sim.engine",
    "per_run_metrics": "gpbal.metrics",
    "aggregate": "gpbal.metrics",
}
#: exported under another name than in their module
_RENAMED = {"fit": ("gpbal.gp.fit", "fit_gp")}

__all__ = sorted([*_EXPORTS, *_RENAMED])


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif name in _RENAMED:
        module, attr = _RENAMED[name]
        value = getattr(importlib.import_module(module), attr)
    else:
        raise AttributeError(f"module 'gpbal' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
