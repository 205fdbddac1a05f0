"""The default CLI configuration and the default Python objects agree field by field: a controller, robot,
trajectory, data collector or GP fit built by ``gpbal-evaluate`` on its defaults equals the one built from
Python with no arguments."""

import dataclasses
import inspect

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from gpbal.cli import config_dir
from gpbal.config.schema import EvalSettings, EvaluateConfig, LearningConfig, SimConfig, register_configs
from gpbal.config.seeds import resolve_seeds
from gpbal.control.eic import EICController
from gpbal.control.models import GPControlModel
from gpbal.control.mpc import ExecutionSettings, MPCSettings
from gpbal.control.solvers import LBFGS, GaussNewton
from gpbal.data.collect import OpenLoopCollector
from gpbal.gp.settings import GPFitSettings
from gpbal.pipeline.common import build, build_mpc_settings, build_robot
from gpbal.robots import make_robot
from gpbal.sim.engine import simulate
from gpbal.sim.initial import initial_states

TRAJECTORIES = {"furuta": ["composite_sine", "square_wave"], "bikebot": ["straight", "sinusoid", "circle"]}


@pytest.fixture(autouse=True)
def hydra_ctx():
    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        yield
    GlobalHydra.instance().clear()


def plain(value):
    """Tuples, lists and OmegaConf containers compared as nested lists."""
    if isinstance(value, (list, tuple)) or OmegaConf.is_list(value):
        return [plain(v) for v in value]
    return value


def defaults_of(fn) -> dict:
    return {k: p.default for k, p in inspect.signature(fn).parameters.items() if p.default is not p.empty}


@pytest.mark.parametrize("robot", ["furuta", "bikebot"])
def test_eic_from_the_cli_is_eic_from_python(robot):
    cfg = compose("evaluate", overrides=[f"robot={robot}", "controller=eic"])
    node = OmegaConf.to_container(cfg.controller, resolve=True)
    node.pop("name")
    cli = build(OmegaConf.create(node), "controller")
    py = EICController()
    r = make_robot(robot)
    assert cli.overrides == py.overrides == {}
    assert (cli.feedforward, cli.fd_step) == (py.feedforward, py.fd_step)
    assert cli.gains_for(r) == py.gains_for(r) == r.eic_gains
    expected = (4.0, 4.0, 5.0, 5.0, 0.1) if robot == "furuta" else (0.5, 1.0, 4.0, 6.0, 0.25)
    assert dataclasses.astuple(r.eic_gains) == expected


def test_a_gain_set_on_the_cli_replaces_only_that_gain():
    cfg = compose("evaluate", overrides=["robot=bikebot", "controller=eic", "controller.eps=0.3"])
    node = OmegaConf.to_container(cfg.controller, resolve=True)
    node.pop("name")
    gains = build(OmegaConf.create(node), "controller").gains_for(make_robot("bikebot"))
    assert dataclasses.astuple(gains) == (0.5, 1.0, 4.0, 6.0, 0.3)


@pytest.mark.parametrize("robot,frame", [("furuta", "none"), ("bikebot", "heading")])
def test_robot_defaults_come_from_the_robot_class(robot, frame):
    cfg = compose("train", overrides=[f"robot={robot}"])
    r = build_robot(cfg)
    assert cfg.gp.frame == r.gp_frame == frame
    assert list(cfg.robot.gp_inputs) == list(r.gp_inputs)
    assert cfg.robot.x0_std is None  # initial_states then uses r.x0_std
    assert len(r.x0_std) == r.x_dim


@pytest.mark.parametrize("robot,trajectory", [(r, t) for r, ts in TRAJECTORIES.items() for t in ts])
def test_trajectory_presets_are_the_class_defaults(robot, trajectory):
    cfg = compose("evaluate", overrides=[f"robot={robot}", f"trajectory={trajectory}"])
    cli = build(cfg.trajectory, "trajectory")
    assert {k: plain(v) for k, v in vars(cli).items()} == {k: plain(v) for k, v in vars(type(cli)()).items()}


def test_furuta_data_and_gp_fit_are_the_class_defaults():
    cfg = compose("train", overrides=["robot=furuta"])
    resolve_seeds(cfg)  # a null sub-seed is the root seed, 0 by default: the dataclass default
    cli = build(cfg.data.collector, "data.collector")
    for f in dataclasses.fields(OpenLoopCollector):
        assert plain(getattr(cli, f.name)) == plain(getattr(OpenLoopCollector(), f.name)), f.name
    assert GPFitSettings.from_dict(OmegaConf.to_container(cfg.gp.fit)) == GPFitSettings()


def test_sim_eval_and_variance_defaults_match_the_functions():
    sim, ev, learning = SimConfig(), EvalSettings(), LearningConfig()
    assert (sim.dt, sim.plant_dt) == (defaults_of(simulate)["dt"], defaults_of(simulate)["plant_dt"])
    root = EvaluateConfig().seed  # eval.seeds null: one initial-condition draw, the root seed's
    assert (ev.n_runs, list(ev.seeds or [root])) == (defaults_of(initial_states)["n_runs"],
                                                     list(defaults_of(initial_states)["seeds"]))
    keys = ("variance", "variance_tol", "mean", "mean_tol")
    for fn in (GPControlModel.from_checkpoint, GPControlModel.from_gps):
        assert tuple(getattr(learning, k) for k in keys) == tuple(defaults_of(fn)[k] for k in keys)
    cfg = compose("evaluate", overrides=["controller=gpmpc"])
    assert tuple(cfg.controller[k] for k in keys) == tuple(getattr(learning, k) for k in keys)


def test_furuta_mpc_from_the_cli_is_mpc_settings_from_python():
    """``controller=gpmpc`` on the Furuta builds ``MPCSettings()`` field by field; what differs is the robot's solver
    (its measured best, ``robot.mpc.solver``) and where compiled artefacts go (the run's cache directory)."""
    cli = build_mpc_settings(compose("evaluate", overrides=["robot=furuta", "controller=gpmpc"]))
    py = MPCSettings()
    diff = {f.name: (getattr(cli, f.name), getattr(py, f.name)) for f in dataclasses.fields(MPCSettings)
            if plain(getattr(cli, f.name)) != plain(getattr(py, f.name))}
    assert set(diff) == {"solver", "execution"}
    assert cli.solver == GaussNewton() and cli.solver.max_iter == 1
    assert dataclasses.replace(cli.execution, compile_cache_dir=None) == ExecutionSettings()


@pytest.mark.parametrize("name, cls", [("gauss_newton", GaussNewton), ("lbfgs", LBFGS)])
def test_solver_presets_are_the_solver_dataclasses(name, cls):
    """``controller/solver=NAME`` builds the solver dataclass with no arguments: its defaults stand there alone."""
    cli = build_mpc_settings(compose("evaluate", overrides=["controller=gpmpc", f"controller/solver={name}"]))
    assert cli.solver == cls()
    one = build_mpc_settings(compose("evaluate", overrides=["controller=gpmpc", f"controller/solver={name}",
                                                            "controller.solver.max_iter=7"]))
    assert one.solver == dataclasses.replace(cls(), max_iter=7)


def test_a_moved_mpc_key_is_named_with_its_new_place():
    cfg = compose("evaluate", overrides=["controller=gpmpc", "+controller.mpc.max_iter=2"])
    with pytest.raises(ValueError, match="max_iter -> controller.solver.max_iter"):
        build_mpc_settings(cfg)


def test_the_batched_solvers_take_their_defaults_from_the_solver_dataclasses():
    """``batched_lbfgs`` / ``batched_gauss_newton`` called without settings run as ``LBFGS()`` / ``GaussNewton()``:
    each solver default stands in its dataclass alone (they were 30 / 10 iterations beside 15 / 1)."""
    import dataclasses
    import inspect

    from gpbal.control.newton import batched_gauss_newton
    from gpbal.control.optim import batched_lbfgs
    from gpbal.control.solvers import LBFGS, GaussNewton

    for fn, cls in ((batched_lbfgs, LBFGS), (batched_gauss_newton, GaussNewton)):
        params = inspect.signature(fn).parameters
        # trust_radius: "off" is 0 in the dataclass (a YAML-friendly number) and inf in the routine
        shared = [f.name for f in dataclasses.fields(cls) if f.name in params and f.name != "trust_radius"]
        assert {"max_iter", "gtol", "ftol"} <= set(shared)
        for name in shared:
            assert params[name].default == getattr(cls(), name), (fn.__name__, name)
