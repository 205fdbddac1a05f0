"""``data.closed_loop`` read from a config and checked before any work, torch-free (the config checks call
:func:`check_closed_loop`; :mod:`gpbal.pipeline.closed_loop_data` runs the step)."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from gpbal.data.closed_loop_settings import ClosedLoopData
from gpbal.data.collector_settings import MIN_TRAIN_POINTS

__all__ = ["check_closed_loop", "closed_loop_settings", "trajectory_node"]


def closed_loop_settings(cfg: DictConfig) -> ClosedLoopData:
    """``data.closed_loop`` as the typed settings (the defaults, off, where the node is absent)."""
    node = cfg.data.get("closed_loop")
    if node is None:
        return ClosedLoopData()
    plain = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
    return ClosedLoopData(**plain)


def trajectory_node(cfg: DictConfig, closed: ClosedLoopData):
    return closed.trajectory if closed.trajectory is not None else cfg.get("trajectory")


def _collector_value(cfg: DictConfig, name: str):
    """``data.collector.<name>``, else the default of its settings class (a collector of the library's)."""
    from gpbal.data.collector_settings import OpenLoopSettings, TrackingTrialsSettings

    node = cfg.data.collector
    settings = TrackingTrialsSettings if "TrackingTrials" in str(node.get("_target_", "")) else OpenLoopSettings
    return node.get(name, getattr(settings, name))


def check_closed_loop(cfg: DictConfig) -> None:
    """With ``data.closed_loop.fraction > 0``: a GP-MPC controller and a trajectory for the loop, seeds apart from
    the evaluation's, a control period that is a whole number of log periods, and training-set sizes the split
    can serve; ``ValueError`` naming the value otherwise. Torch-free."""
    closed = closed_loop_settings(cfg)
    if not closed.on:
        return
    controller = cfg.get("controller")
    if controller is None or "mpc" not in controller:
        raise ValueError(f"data.closed_loop.fraction={closed.fraction:g} needs a GP-MPC controller for the closed "
                         "loop and this config has none (a train config): run evaluate.py with controller=gpmpc, "
                         "which trains its GPs into paths.cache_dir")
    if trajectory_node(cfg, closed) is None:
        raise ValueError("data.closed_loop.trajectory is unset and the config has no trajectory to use")
    if "eval" in cfg:
        seeds = list(cfg.eval.seeds) if cfg.eval.get("seeds") is not None else [int(cfg.get("seed", 0))]
        if closed.seed in seeds:
            raise ValueError(f"data.closed_loop.seed={closed.seed} is one of eval.seeds {seeds}: the training "
                             "runs would start where the evaluated runs start; pick another seed")
    log_dt, dt = float(_collector_value(cfg, "log_dt")), float(cfg.sim.dt)
    ratio = dt / log_dt
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ValueError(f"data.closed_loop: sim.dt={dt} is not a whole multiple of data.collector.log_dt={log_dt}"
                         " (the closed-loop samples are logged at the pool's rate)")
    w = closed.diff_half_width if closed.diff_half_width is not None else _collector_value(cfg, "diff_half_width")
    per_run = int(round(closed.duration / log_dt)) - 2 * int(w) + 1
    closed.check_counts(int(cfg.data.n_train), per_run, MIN_TRAIN_POINTS)
    if cfg.gp.get("hypers") == "fixed":  # the reference GP is fitted the same way
        closed.check_counts(int(cfg.gp.reference_n_train), per_run, MIN_TRAIN_POINTS, key="gp.reference_n_train")
