"""``data.closed_loop`` (Hydra glue of :mod:`gpbal.data.closed_loop`): its checks before any work, what it adds to
the checkpoint's config (and so to the GP cache key), and the fit with closed-loop data.

The closed loop is the evaluation's loop: the run's GP-MPC settings (``controller``), its control period and
sensor (``sim``), its initial-state spread (``robot.x0_std``), on ``data.closed_loop.trajectory`` (None: the
run's ``trajectory``), with ``data.closed_loop.seed`` for the initial states and the noise. All of that shapes the
GPs, so :func:`closed_loop_record` puts it into the checkpoint config when the step is on. Nothing here imports
torch at module level. Reading and checking the settings from a config is :mod:`gpbal.config.closed_loop`'s
(the config checks call it before the heavy imports).
"""

from __future__ import annotations

from collections.abc import Callable

from omegaconf import DictConfig, OmegaConf

from gpbal.config.closed_loop import closed_loop_settings, trajectory_node
from gpbal.data.closed_loop_settings import without_unset

__all__ = ["closed_loop_record", "fit_closed_loop"]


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
    return {**without_unset(OmegaConf.to_container(cfg.data.closed_loop, resolve=True)),
            "trajectory": plain(trajectory_node(cfg, closed)), "controller": controller, "sim": plain(cfg.sim),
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
    trajectory = build(trajectory_node(cfg, closed), "data.closed_loop.trajectory")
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
                                   half_width=closed.diff_half_width, pairs=closed.pairs,
                                   segment_offset=int(ds.segment.max()) + 1 if len(ds) else 0, progress=show)

    return fit_with_closed_loop(fit, ds, int(cfg.data.n_train), closed, run)
