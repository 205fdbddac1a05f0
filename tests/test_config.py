"""Every config composes and validates; misspelt keys and out-of-range values fail naming the key."""

import itertools
import math
import os

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError

from gpbal.config.schema import register_configs, validate
from gpbal.control.eic import EICController
from gpbal.pipeline.common import build, build_mpc_settings, build_robot

CONF = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "conf")
ROBOT_TRAJ = {"furuta": ["composite_sine", "square_wave"], "bikebot": ["straight", "sinusoid", "circle"]}


def options(group):
    return sorted(f[:-5] for f in os.listdir(os.path.join(CONF, group)) if f.endswith(".yaml"))


@pytest.fixture(autouse=True)
def hydra_ctx():
    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        yield
    GlobalHydra.instance().clear()


@pytest.mark.parametrize("robot", options("robot"))
@pytest.mark.parametrize("logger", options("logger"))
def test_train_composes(robot, logger):
    cfg = compose("train", overrides=[f"robot={robot}", f"logger={logger}"])
    validate(cfg)
    assert cfg.data.collector._target_.startswith("gpbal.data.collect.")


@pytest.mark.parametrize("robot,controller,trajectory", [
    (r, c, t) for r in ROBOT_TRAJ for c, t in itertools.product(options("controller"), ROBOT_TRAJ[r])
])
def test_evaluate_composes_and_builds(robot, controller, trajectory):
    cfg = compose("evaluate", overrides=[f"robot={robot}", f"controller={controller}", f"trajectory={trajectory}"])
    validate(cfg)
    r = build_robot(cfg)
    traj = build(cfg.trajectory, "trajectory")
    traj.check_robot(robot, r.m)  # raises if the trajectory is for another robot
    ref = traj(torch.zeros(1, 1, dtype=torch.float64))
    assert ref.pos.shape == (1, 1, r.m) and torch.isfinite(ref.pos).all()
    if "mpc" in cfg.controller:
        assert build(cfg.controller.mpc, "controller.mpc").horizon >= 1
    else:
        node = OmegaConf.to_container(cfg.controller, resolve=True)
        node.pop("name")
        assert isinstance(build(OmegaConf.create(node), "controller"), EICController)


@pytest.mark.parametrize("robot,gains", [("furuta", (5.0, 5.0, 0.1)), ("bikebot", (4.0, 6.0, 0.25))])
def test_inverse_dynamics_gains_come_from_the_robot(robot, gains):
    """The Furuta keeps the paper's k_p = k_d = 5, eps = 0.1; the bikebot uses its EIC's (README, Design decisions)."""
    mpc = build(compose("evaluate", overrides=[f"robot={robot}", "controller=gpmpc"]).controller.mpc, "controller.mpc")
    assert (mpc.k_p, mpc.k_d, mpc.eps) == gains
    assert mpc.k_d**2 > 4 * mpc.k_p  # Lemma 2


def test_bikebot_data_trials_are_consistent():
    """Seven paper trials and seven dithered ones; every per-trial list has one entry per trial."""
    col = build(compose("train", overrides=["robot=bikebot"]).data.collector, "data.collector")
    scale = col._per_trial("dither_scale")
    assert len(col.amplitudes) == 14 and int((scale == 0).sum()) == 7
    assert col._per_trial("speed_amplitude").numel() == 14


def test_robot_default_trajectory():
    assert compose("evaluate", overrides=["robot=bikebot"]).trajectory._target_.endswith("Circle")
    assert compose("evaluate").trajectory._target_.endswith("CompositeSine")


@pytest.mark.parametrize("override,key", [
    ("eval.n_rns=3", "n_rns"),
    ("sim.dtt=0.01", "dtt"),
    ("robot.mismach=none", "mismach"),
])
def test_misspelt_key_fails_naming_it(override, key):
    with pytest.raises((ConfigCompositionException, ConfigKeyError)) as err:
        compose("evaluate", overrides=[override])
    assert key in str(err.value) + str(err.value.__cause__)


@pytest.mark.parametrize("override,message", [
    ("eval.duration=-1", "eval.duration"),
    ("eval.n_runs=0", "eval.n_runs"),
    ("sim.dt=0.0215", "sim.dt=0.0215"),
    ("sim.plant_dt=0.002", "sim.plant_dt"),
    ("sim.sensor=camera", "sim.sensor"),
    ("controller.k0=-1", "controller.k0"),
    ("robot.name=spaceship", "robot.name"),
    ("logger.kind=tensorboard", "logger.kind"),
    ("data.n_train=0", "data.n_train"),
    ("eval.steady_fraction=2", "eval.steady_fraction"),
])
def test_out_of_range_fails_naming_it(override, message):
    cfg = compose("evaluate", overrides=[override])
    with pytest.raises(ValueError, match=message.replace(".", r"\.")):
        validate(cfg)


def test_misspelt_trajectory_parameter_named():
    cfg = compose("evaluate", overrides=["+trajectory.a3=1.0"])
    with pytest.raises(ValueError, match="a3"):
        build(cfg.trajectory, "trajectory")


#: initial conditions per point: the paper's tables 64 or more; the Theorem 1 sweeps 16 (their replicates are the
#: training draws: within one GP every run reaches the same orbit)
MIN_RUNS = {"fig10a": 16, "fig10b": 16, "theorem1": 16}


@pytest.mark.parametrize("experiment,controller",
                         [(e, c) for e in options("experiment") for c in options("controller")])
def test_experiments_compose_with_every_controller(experiment, controller):
    cfg = compose("evaluate", overrides=[f"experiment={experiment}", f"controller={controller}"])
    validate(cfg)
    assert cfg.experiment == experiment and cfg.eval.n_runs * len(cfg.eval.seeds) >= MIN_RUNS.get(experiment, 64)


NOISE = [0.0030680] * 2  # 2 counts of the 4096-count encoders
GN = "gpbal.control.solvers.GaussNewton"
SWEEPS = {  # experiment: what every point of its sweep must be
    "fig10a": {"controller.name": "gpmpc", "controller.mpc.nu": 1.0, "data.collector.position_noise_std": NOISE,
               "robot.mpc.solver._target_": GN, "data.collector.n_swings": 300, "gp.fit.restarts": 4,
               "robot.mpc.solver.gradient": "autograd"},
    "fig10b": {"controller.name": "gpmpc", "data.n_train": 50, "data.split_seed": 0,
               "data.collector.position_noise_std": NOISE, "robot.mpc.solver._target_": GN,
               "robot.mpc.solver.gradient": "autograd"},
    "theorem1": {"controller.name": "gpmpc", "data.collector.position_noise_std": NOISE,
                 "robot.mpc.solver._target_": GN, "robot.mpc.solver.gradient": "autograd"},
}


def _grid(value) -> list[str]:
    """A sweeper parameter's values: ``a,b,c`` or ``range(n)``."""
    text = str(value)
    if text.startswith("range("):
        return [str(v) for v in range(*(int(a) for a in text[6:-1].split(",")))]
    return text.split(",")


@pytest.mark.parametrize("experiment", sorted(SWEEPS))
@pytest.mark.parametrize("end", [0, -1])
def test_theorem1_sweeps_compose_at_their_grid_corners(experiment, end):
    """Every swept key exists and validates at the first and at the last value of its grid; the points are the
    learning controller on the Furuta composite sine over two periods, with the Theorem 1 estimate on."""
    from omegaconf import OmegaConf

    params = compose("evaluate", overrides=[f"experiment={experiment}"], return_hydra_config=True).hydra.sweeper.params
    point = [f"{k}={_grid(v)[end]}" for k, v in params.items()]
    cfg = compose("evaluate", overrides=[f"experiment={experiment}", *point])
    validate(cfg)
    build_mpc_settings(cfg)  # the settings accept the point (nu_horizon=sum needs autograd)
    assert cfg.robot.name == "furuta" and cfg.trajectory._target_.endswith("CompositeSine")
    assert cfg.eval.duration == pytest.approx(4 * math.pi) and cfg.eval.steady_fraction == 0.5 and cfg.eval.theorem1
    assert cfg.eval.n_runs * len(cfg.eval.seeds) >= MIN_RUNS[experiment]
    for key, want in SWEEPS[experiment].items():
        assert OmegaConf.select(cfg, key) == want
    for p in point:
        key, value = p.split("=")
        got = OmegaConf.select(cfg, key)
        assert (float(got) == float(value)) if isinstance(got, (int, float)) else (got == value)
    assert {"fig10a": {"gp.hypers", "data.n_train", "data.split_seed"},
            "fig10b": {"controller.mpc.nu", "controller.mpc.nu_horizon"},
            "theorem1": {"data.n_train", "controller.mpc.nu", "data.split_seed"}}[experiment] == set(params)


@pytest.mark.parametrize("robot,default", [("furuta", ("gauss_newton", 1)), ("bikebot", ("gauss_newton", 3))])
def test_solver_group_defaults_per_robot_and_overrides_on_any_robot(robot, default):
    def solver(*overrides):
        built = build_mpc_settings(compose("evaluate", overrides=[f"robot={robot}", *overrides])).solver
        return {"GaussNewton": "gauss_newton", "LBFGS": "lbfgs"}[type(built).__name__], built.max_iter

    assert solver("controller=gpmpc") == default
    assert solver("controller=gpmpc", "controller/solver=lbfgs") == ("lbfgs", 15)
    assert solver("controller=gpmpc", "controller/solver=gauss_newton") == ("gauss_newton", 1)
    assert solver("controller=gpmpc_gn") == ("gauss_newton", 1)
    assert solver("controller=gpmpc_gn", "controller/solver=lbfgs") == ("lbfgs", 15)
    assert solver("controller=oracle") == ("lbfgs", 15)


def test_hardware_sensor_preset_composes(cfg_of):
    from gpbal.config.schema import validate

    obj = validate(cfg_of("evaluate", ["sim=hardware", "logger=none"]))
    assert obj.sim.sensor == "encoder" and obj.sim.encoder.rate == 1000.0 and obj.sim.encoder.quantize
    with pytest.raises(ValueError, match="sim.encoder.rate"):
        validate(cfg_of("evaluate", ["sim=hardware", "sim.encoder.rate=300", "logger=none"]))
    with pytest.raises(ValueError, match="sim.encoder.rate"):
        validate(cfg_of("evaluate", ["sim.encoder.rate=-1", "logger=none"]))


def test_mismatch_experiment_composes_with_a_gap(cfg_of):
    obj = validate(cfg_of("evaluate", ["experiment=mismatch", "robot.gap=0.5", "controller=gpmpc_gn",
                                       "+robot.plant.tau_c=0.01", "logger=none"]))
    assert obj.robot.mismatch == "vendor_gap" and obj.robot.gap == 0.5 and obj.robot.plant == {"tau_c": 0.01}
    assert obj.eval.n_runs == 32 and obj.eval.seeds == [0, 1]


@pytest.mark.parametrize("robot, solver, gradient, trust_radius, max_iter",
                         [("furuta", "gauss_newton", "linearised", 0.0, 1),
                          ("bikebot", "gauss_newton", "linearised", 1.0, 3)])
def test_each_robot_gets_its_measured_solver(robot, solver, gradient, trust_radius, max_iter):
    """controller=gpmpc builds the solver settings each robot's yaml names (docs/solver_profile.md), and
    controller/solver=lbfgs switches the Gauss-Newton-only gradient back to autograd."""
    from gpbal.control.solvers import LBFGS, GaussNewton

    mpc = build_mpc_settings(compose("evaluate", overrides=[f"robot={robot}", "controller=gpmpc"]))
    assert mpc.solver == GaussNewton(max_iter=max_iter, gradient=gradient, trust_radius=trust_radius)
    lbfgs = build_mpc_settings(compose("evaluate", overrides=[f"robot={robot}", "controller=gpmpc",
                                                              "controller/solver=lbfgs"]))
    assert lbfgs.solver == LBFGS() and not lbfgs.solver.linearised


@pytest.mark.parametrize(("key", "other", "bad"), [("parallel_rollout_max_batch", 0, -1), ("damping_trials", 1, 0)])
def test_small_batch_solver_settings_are_the_library_defaults_and_settable(key, other, bad):
    """controller=gpmpc builds MPCSettings' own parallel_rollout_max_batch and damping_trials; the command line
    sets them, and a bad value is refused before any work, naming the key."""
    from gpbal.control.settings import ExecutionSettings

    mpc = build_mpc_settings(compose("evaluate", overrides=["robot=bikebot", "controller=gpmpc"]))
    assert getattr(mpc.execution, key) == getattr(ExecutionSettings, key)
    cfg = compose("evaluate", overrides=["controller=gpmpc", f"controller.mpc.execution.{key}={other}"])
    assert getattr(build_mpc_settings(cfg).execution, key) == other
    cfg = compose("evaluate", overrides=["controller=gpmpc", f"controller.mpc.execution.{key}={bad}"])
    with pytest.raises(Exception, match=key):
        build_mpc_settings(cfg)


@pytest.mark.parametrize("override,message", [
    ("eval.seeds=[0,1,0]", r"eval.seeds=\[0, 1, 0\] repeats \[0\]"),
    ("robot.gap=0.5", r"robot.gap=0.5 scales the mismatch preset's departure .* robot.mismatch=none has none"),
    ("+robot.plant.delay_s=1000", r"robot.plant.delay_s=1000 s is outside \[0, 1.0\] s"),
    ("+robot.plant.delay_s=-0.1", r"robot.plant.delay_s=-0.1 s is outside"),
    ("sim.encoder.noise_std=[1e6,1e6]", r"sim.encoder.noise_std=\[1000000.0, 1000000.0\]: each entry"),
    ("+data.collector.position_noise_std=[3.0,0.0]", r"data.collector.position_noise_std=\[3.0, 0.0\]"),
])
def test_silent_values_are_refused_naming_them(override, message):
    """Values that ran to a wrong or meaningless result (duplicate seeds counted twice, a gap on the nominal
    plant labelled as gapped, a delay longer than any run, noise no sensor has) fail validation."""
    cfg = compose("evaluate", overrides=["sim=hardware", override] if "encoder" in override else [override])
    with pytest.raises(ValueError, match=message):
        validate(cfg)


def test_encoder_settings_without_the_encoder_are_refused():
    with pytest.raises(ValueError, match=r"sim.encoder.noise_std is set but sim.sensor=ideal"):
        validate(compose("evaluate", overrides=["sim.encoder.noise_std=[0.01,0.01]"]))
    validate(compose("evaluate", overrides=["sim.sensor=encoder", "sim.encoder.noise_std=[0.01,0.01]"]))


def test_delay_longer_than_the_run_is_refused():
    cfg = compose("evaluate", overrides=["eval.duration=0.5", "+robot.plant.delay_s=0.6"])
    with pytest.raises(ValueError, match=r"not shorter than eval.duration=0.5"):
        validate(cfg)


def test_schemas_are_not_offered_as_group_options():
    """The ConfigStore schemas type the groups but are not choices (Hydra listed robot=robot_schema)."""
    loader = GlobalHydra.instance().config_loader()
    for group in ("robot", "controller", "sim", "logger", "data", "gp", "paths"):
        assert not [o for o in loader.get_group_options(group) if o.endswith("_schema")], group
    with pytest.raises(ConfigCompositionException, match="Could not find 'robot/robot_schema'"):
        compose("evaluate", overrides=["robot=robot_schema"])
    with pytest.raises((ConfigCompositionException, ConfigKeyError), match="mismach"):
        compose("evaluate", overrides=["robot.mismach=none"])  # still typed by the schema


def test_generated_schemas_pickle_by_reference():
    """hydra/launcher=joblib sends the schemas to its workers by pickle: a class pickled by value there
    (RobotMPC, built by make_dataclass) was "not a subclass of RobotMPC" and every joblib sweep failed."""
    import pickle

    from gpbal.config.schema import RobotMPC

    assert pickle.loads(pickle.dumps(RobotMPC)) is RobotMPC


@pytest.mark.parametrize("experiment", [None, *options("experiment")])
def test_where_a_sweep_writes_does_not_name_its_points(experiment):
    """``paths.cache_dir=/some/dir`` on a sweep's command line must not enter the points' directory names (its
    slashes would nest them, and a resumed sweep elsewhere would not find its points)."""
    overrides = [f"experiment={experiment}"] if experiment else []
    for name in ("evaluate", "train") if experiment is None else ("evaluate",):
        hydra = compose(name, overrides=overrides, return_hydra_config=True).hydra
        excluded = set(hydra.job.config.override_dirname.exclude_keys)
        assert {"paths.cache_dir", "paths.sweep_dir", "paths.log_dir", "paths.root_dir", "logger"} <= excluded, name


def test_a_long_point_name_is_cut_to_a_head_and_a_hash():
    from gpbal.config.schema import DIRNAME_MAX, short_dirname

    short = "data.n_train=50,data.split_seed=0"
    assert short_dirname(short) == short
    long_a = ",".join(f"data.closed_loop.field_{i}=value_{i}" for i in range(12))
    long_b = long_a.replace("value_11", "value_12")
    a, b = short_dirname(long_a), short_dirname(long_b)
    assert len(a.encode()) <= DIRNAME_MAX and a != b and a.startswith(long_a[:150])  # distinct points stay apart
    for name in ("evaluate", "train"):
        hydra = compose(name, overrides=[], return_hydra_config=True).hydra
        assert "gpbal.dirname:${hydra.job.override_dirname}" in OmegaConf.to_container(hydra.sweep)["subdir"]
