"""``data.closed_loop`` (Hydra glue of :mod:`gpbal.data.closed_loop`): its checks before any work, what it adds to
the checkpoint's config (and so to the GP cache key), and the fit with closed-loop data.

The closed loop is the evaluation's loop: the run's GP-MPC settings (``controller``), its control period and
sensor (``sim``), its initial-state spread (``robot.x0_std``), on ``data.closed_loop.trajectory`` (None: the
run's ``trajectory``), with ``data.closed_loop.seed`` for the initial states and the noise. All of that shapes the
GPs, so :func:`closed_loop_record` puts it into the checkpoint config when the step is on. Nothing here imports
torch at module level: the config checks call :func:`check_closed_loop` before the heavy imports.
"""

from __future__ import annotations

from collections.abc import Callable

from omegaconf import DictConfig, OmegaConf

from gpbal.data.closed_loop_settings import ClosedLoopData

__all__ = ["check_closed_loop", "closed_loop_record", "closed_loop_settings", "fit_closed_loop"]


def closed_loop_settings(cfg: DictConfig) -> ClosedLoopData:
    """``data.closed_loop`` as the typed settings (the defaults, off, where the node is absent)."""
    node = cfg.data.get("closed_loop")
    if node is None:
        return ClosedLoopData()
    plain = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
    return ClosedLoopData(**plain)


def _trajectory_node(cfg: DictConfig, closed: ClosedLoopData):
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
    if _trajectory_node(cfg, closed) is None:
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
    from gpbal.config.schema import MIN_TRAIN_POINTS

    per_run = int(round(closed.duration / log_dt)) - 2 * int(_collector_value(cfg, "diff_half_width")) + 1
    closed.check_counts(int(cfg.data.n_train), per_run, MIN_TRAIN_POINTS)
    if cfg.gp.get("hypers") == "fixed":  # the reference GP is fitted the same way
        closed.check_counts(int(cfg.gp.reference_n_train), per_run, MIN_TRAIN_POINTS, key="gp.reference_n_train")


def closed_loop_record(cfg: DictConfig) -> dict | None:
    """What the closed-loop data depend on, for the checkpoint config (None when the step is off): the settings
    with the trajectory resolved, the controller (without ``mpc.execution``, speed only), ``sim`` and
    ``robot.x0_std``."""
    closed = closed_loop_settings(cfg)
    if not closed.on:
        return None
    plain = lambda node: OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node  # noqa: E731
    controller = plain(cfg.controller)
    controller.get("mpc", {}).pop("execution", None)
    controller.pop("name", None)
    return {**OmegaConf.to_container(cfg.data.closed_loop, resolve=True),
            "trajectory": plain(_trajectory_node(cfg, closed)), "controller": controller, "sim": plain(cfg.sim),
            "x0_std": plain(cfg.robot.get("x0_std"))}


def fit_closed_loop(cfg: DictConfig, robot, ds, fit: Callable[..., tuple[dict, dict]],
                    progress: bool | None = None) -> tuple[dict, dict]:
    """:func:`~gpbal.data.closed_loop.fit_with_closed_loop` with the run's controller, trajectory, sensor and
    initial-state spread; ``fit(ds, n, extra_train=None)`` is the pipeline's fit. Returns ``(gps, metrics)``."""
    from gpbal.control.learning import LearningController
    from gpbal.control.models import GPControlModel
    from gpbal.data.closed_loop import collect_closed_loop, fit_with_closed_loop
    from gpbal.pipeline.nodes import build, build_mpc_settings
    from gpbal.sim.initial import initial_states
    from gpbal.sim.sensor_settings import EncoderSettings
    from gpbal.sim.sensors import make_sensor

    closed = closed_loop_settings(cfg)
    trajectory = build(_trajectory_node(cfg, closed), "data.closed_loop.trajectory")
    trajectory.check_robot(robot.name, robot.m)
    settings = build_mpc_settings(cfg)
    collector = build(cfg.data.collector, "data.collector")
    encoder = EncoderSettings(**OmegaConf.to_container(cfg.sim.encoder, resolve=True))
    x0_std = cfg.robot.get("x0_std")
    s0, _ = initial_states(robot, trajectory, None if x0_std is None else list(x0_std), closed.n_runs, [closed.seed])
    show = bool(cfg.get("eval", {}).get("progress", True)) if progress is None else progress

    def run(gps: dict):
        ctl = cfg.controller
        model = GPControlModel.from_gps(gps, robot, frame=cfg.gp.frame, variance=ctl.variance,
                                        variance_tol=ctl.variance_tol, mean=ctl.mean, mean_tol=ctl.mean_tol)
        sensor = make_sensor(cfg.sim.sensor, robot.m, robot.n, robot.angle_resolution, cfg.sim.dt, encoder,
                             seed=closed.seed)
        return collect_closed_loop(robot, LearningController(model, settings), trajectory, s0, closed.duration,
                                   cfg.sim.dt, cfg.sim.plant_dt, sensor, collector, seed=closed.seed,
                                   segment_offset=int(ds.segment.max()) + 1 if len(ds) else 0, progress=show)

    return fit_with_closed_loop(fit, ds, int(cfg.data.n_train), closed, run)
