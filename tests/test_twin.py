"""The hardware twin: the paper's statistic, the rig effects (known answers, seeded determinism) and the
``paper_rig`` presets (compose from the CLI, parameters inside their physical ranges)."""

import dataclasses
import json
import math
import os

import numpy as np
import pytest
import torch

from gpbal.metrics import pooled_metrics
from gpbal.robots import make_robot
from gpbal.sim.engine import Rollout, simulate
from gpbal.sim.rig import RigActuator, RigEffects, RigSensor
from gpbal.sim.sensors import Sensor
from gpbal.trajectories import Stationary


def sine_rollout(robot, amplitude: float, T: int = 4000, B: int = 3) -> Rollout:
    t = np.linspace(0, 10, T, endpoint=False)  # ten whole periods of sin(2 pi t)
    x = np.zeros((B, T, robot.x_dim))
    x[..., 0] = amplitude * np.sin(2 * np.pi * t)
    z = np.zeros((B, T, 2 * robot.m))
    return Rollout(t, x, x, z, np.zeros((B, T, robot.m)), np.zeros((B, T, 2 * robot.n)), np.zeros((B, T, robot.m)),
                   np.zeros(B, bool), np.full(B, np.nan))


def test_pooled_statistic_of_a_sine_is_its_rms_and_the_spread_of_its_magnitude():
    robot = make_robot("furuta")
    out = pooled_metrics(robot, sine_rollout(robot, math.radians(10.0)))["rmse_theta_deg"]
    assert out["rms"] == pytest.approx(10 / math.sqrt(2), rel=1e-6)
    assert out["mean_abs"] == pytest.approx(20 / math.pi, rel=1e-4)
    assert out["std"] == pytest.approx(10 * math.sqrt(0.5 - 4 / math.pi**2), rel=1e-3)


def test_pooled_statistic_leaves_out_fallen_runs():
    robot = make_robot("furuta")
    ro = sine_rollout(robot, 0.1)
    ro.state[1, :, 0] *= 100.0
    ro.failed[1], ro.fail_time[1] = True, 5.0
    assert pooled_metrics(robot, ro)["rmse_theta_deg"]["rms"] == pytest.approx(math.degrees(0.1) / math.sqrt(2))


def test_compare_table_shows_the_pooled_statistic(tmp_path):
    from gpbal.compare import compare

    res = {"robot": "furuta", "controller": "eic", "trajectory": "CompositeSine", "mismatch": "paper_rig",
           "n_runs": 2, "n_failed": 0, "metrics": {"rmse_theta_deg": {"mean": 11.0, "std": 0.1},
                                                   "rmse_alpha_deg": {"mean": 1.5, "std": 0.1}},
           "metrics_pooled": {"rmse_theta_deg": {"rms": 11.2, "std": 8.0}, "rmse_alpha_deg": {"rms": 1.6, "std": 1.1}},
           "per_run": {}}
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "results.json").write_text(json.dumps(res))
    md = compare(str(tmp_path), figures=False, theorem1=False)
    assert "| 11 ± 0.1 | 1.00 | 1.5 ± 0.1 | 1.00 | 11.2 ± 8 | 1.6 ± 1.1 | 11.4 ± 8.1 | 1.6 ± 1.2 |" in md


def test_deadzone_and_actuator_lag_known_answers():
    rig = RigEffects(deadzone=0.5, lag_s=0.05)
    act = RigActuator(rig, 3, 2, 1, (5,))
    u = torch.tensor([[0.3, 1.0], [-2.0, 1.0], [1.5, -1.0]], dtype=torch.float64)
    assert torch.allclose(act.command(u), torch.tensor([[0.0, 1.0], [-1.5, 1.0], [1.0, -1.0]], dtype=torch.float64))
    h, steps = 0.001, 100  # a unit step through the lag: 1 - exp(-t / tau), u_f untouched
    for _ in range(steps):
        y = act.substep(torch.ones(3, 2, dtype=torch.float64), h)
    assert torch.allclose(y[:, 0], torch.full((3,), 1 - math.exp(-steps * h / 0.05), dtype=torch.float64))
    assert torch.equal(y[:, 1], torch.ones(3, dtype=torch.float64))


def test_disturbances_are_seeded_and_have_their_stationary_std():
    rig = RigEffects(ud_dist_std=0.3, alpha_dist_std=2.0, dist_tau=0.1, seed=7)
    a, b = RigActuator(rig, 4000, 1, 1, (3,)), RigActuator(rig, 4000, 1, 1, (3,))
    for _ in range(20):
        a.advance(0.02)
        b.advance(0.02)
    assert torch.equal(a.d, b.d)  # same seed, same draws
    assert a.d[:, 0].std().item() == pytest.approx(0.3, rel=0.05)
    assert a.d[:, 1].std().item() == pytest.approx(2.0, rel=0.05)
    c = RigActuator(dataclasses.replace(rig, seed=8), 4000, 1, 1, (3,))
    assert not torch.equal(a.d, c.d)


def test_alpha_disturbance_acts_on_the_internal_acceleration_only():
    robot = make_robot("bikebot")
    act = RigActuator(RigEffects(alpha_dist_std=1.0), 2, 2, 1, robot.alpha_rate_index)
    s = robot.from_x(torch.tensor([[0.0, 0.0, 2.0, 0.0, 0.05, 0.0]] * 2, dtype=torch.float64))
    u = torch.zeros(2, 2, dtype=torch.float64)
    diff = act.dynamics(robot.plant.dynamics)(s, u) - robot.plant.dynamics(s, u)
    assert torch.allclose(diff[:, 5], act.d[:, 2]) and torch.equal(diff[:, :5], torch.zeros(2, 5, dtype=torch.float64))


def test_measurement_bias_is_constant_per_run_and_noise_is_seeded():
    rig = RigEffects(alpha_bias_std=0.01, seed=3)
    sensor = RigSensor(Sensor(1, 1), rig, 1, 1)
    x = torch.zeros(500, 4, dtype=torch.float64)
    sensor.reset(x)
    first, second = sensor(x), sensor(x + 0.1)
    assert torch.allclose(second[:, 2] - 0.1, first[:, 2])  # the same bias at every sample
    assert first[:, 2].std().item() == pytest.approx(0.01, rel=0.15)
    assert torch.equal(first[:, [0, 1, 3]], x[:, [0, 1, 3]])


def test_rig_rollouts_are_reproducible_and_the_default_rig_changes_nothing():
    base = make_robot("furuta")
    s0 = torch.tensor([[0.0, 0.0, 0.02, 0.0]] * 2, dtype=torch.float64)

    class Hold:  # zero input
        def reset(self, *a):
            pass

        def step(self, t, y):
            from gpbal.control.base import ControlOutput

            zero = torch.zeros(y.shape[0], 3, dtype=y.dtype)
            return ControlOutput(zero[:, :1], zero[:, 1:], {})

    def run(robot):
        return simulate(robot, Hold(), Stationary(1), s0, 0.2, progress=False)

    plain = run(base)
    assert base.rig == RigEffects()
    twin = make_robot("furuta", plant={"alpha_dist_std": 1.0, "ud_dist_std": 0.2, "alpha_bias_std": 0.01})
    a, b = run(twin), run(twin)
    assert np.array_equal(a.state, b.state)
    assert not np.allclose(a.state, plain.state)
    assert not np.allclose(a.state[0], a.state[1])  # each run its own realisation


@pytest.mark.parametrize("robot_name", ["furuta", "bikebot"])
def test_paper_rig_composes_from_the_cli_and_stays_inside_its_ranges(robot_name):
    from hydra import compose, initialize_config_dir

    from gpbal.config.schema import register_configs, validate
    from gpbal.pipeline.common import build_robot

    register_configs()
    conf = os.path.join(os.path.dirname(os.path.dirname(__file__)), "conf")
    with initialize_config_dir(config_dir=conf, version_base=None):
        cfg = compose("evaluate", overrides=[f"robot={robot_name}", "robot.mismatch=paper_rig",
                                             f"sim=paper_rig_{robot_name}", "logger=none"])
    validate(cfg)
    robot = build_robot(cfg)
    assert robot.mismatch == "paper_rig"
    values = {**dataclasses.asdict(robot.plant.p), **dataclasses.asdict(robot.rig), "delay_s": robot.delay_s}
    nominal = {**dataclasses.asdict(robot.nominal.p), **dataclasses.asdict(RigEffects()), "delay_s": 0.0}
    changed = {k for k in values if values[k] != nominal[k]} - {"dist_tau"}
    assert changed <= set(robot.twin_ranges), f"paper_rig sets parameters without a stated range: {changed}"
    for key, (lo, hi, source) in robot.twin_ranges.items():
        assert lo <= values[key] <= hi, f"{key}={values[key]} outside [{lo}, {hi}]"
        assert source


def test_ratio_interval_known_answers():
    from gpbal.twin_report import pooled_rms, ratio_interval

    assert pooled_rms(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5))
    assert ratio_interval(np.full(8, 2.0), np.ones(8)) == (2.0, 2.0, 2.0)
    pt, lo, hi = ratio_interval(np.array([1.0, 3.0] * 20), np.full(40, 2.0), n_boot=500)
    assert pt == pytest.approx(math.sqrt(5) / 2)
    assert lo < pt < hi


def test_position_backlash_is_a_play_with_its_dead_band():
    act = RigActuator(RigEffects(backlash=0.2), 1, 2, 1, (5,), position_input=True)
    ramp = np.concatenate([np.linspace(0.0, 1.0, 11), np.linspace(0.9, 0.0, 10)])  # up to 1, back down to 0
    out = [act.substep(torch.tensor([[v, 0.5]], dtype=torch.float64), 0.001)[0].tolist() for v in ramp]
    fork = np.array([o[0] for o in out])
    # engaged at the start (centred), then the play: rising, the fork trails by b/2 once 0.1 is taken up
    expect_up = np.maximum(0.0, ramp[:11] - 0.1)
    # reversing at 1 (fork 0.9): the fork holds for 0.2 of command, then leads by b/2
    expect_down = np.minimum(0.9, ramp[11:] + 0.1)
    assert np.allclose(fork[:11], expect_up) and np.allclose(fork[11:], expect_down)
    assert all(o[1] == 0.5 for o in out)  # u_f untouched


def test_gear_backlash_transmits_no_torque_until_the_gap_is_crossed():
    robot = make_robot("furuta")
    b, V, h = 0.004, 2.0, 1e-4
    act = RigActuator(RigEffects(backlash=b), 1, 1, 1, (3,), plant=robot.plant)
    s = torch.zeros(1, 4, dtype=torch.float64)
    u = torch.full((1, 1), V, dtype=torch.float64)
    tau = float(robot.plant.actuation(s[:, 1], u[:, 0]))
    # at rest, the motor side crosses half the (centred) gap at tau / c: (b / 2) c / tau seconds without torque
    dead = 0.5 * b * robot.plant.motor_damping / tau
    steps = [float(act.substep(u, h, s)[0, 0]) for _ in range(int(2 * dead / h))]
    first = next(i for i, v in enumerate(steps) if v == V)
    assert steps[0] == 0.0 and first * h == pytest.approx(dead, abs=2 * h)
    reverse = act.substep(-u, h, s)  # the torque reverses: the gap opens again
    assert float(reverse[0, 0]) == 0.0


def test_stiction_holds_the_joint_below_breakaway_and_releases_above():
    from gpbal.control.base import ControlOutput

    class Volts:
        def __init__(self, v):
            self.v = v

        def reset(self, *a):
            pass

        def step(self, t, y):
            u = torch.full((y.shape[0], 1), self.v, dtype=y.dtype)
            return ControlOutput(u, torch.zeros(y.shape[0], 2, dtype=y.dtype), {})

    s0 = torch.tensor([[0.0, 0.0, math.pi, 0.0]], dtype=torch.float64)  # hanging, at rest

    def arm(volts, **plant):
        robot = make_robot("furuta", plant=plant)
        ro = simulate(robot, Volts(volts), Stationary(1), s0, 0.5, progress=False, fall_angle=10.0)
        return ro.state[0, :, 0]

    assert np.all(arm(0.3, stiction=0.4) == 0.0)  # held exactly: the arm never moves
    assert arm(0.5, stiction=0.4)[-1] > 0.05  # beyond breakaway it turns
    assert arm(0.3, stiction=0.4)[-1] != arm(0.3)[-1]


def test_stiction_stops_the_joint_at_a_reversal():
    robot = make_robot("furuta", plant={"stiction": 0.5})
    act = RigActuator(robot.rig, 1, 1, 1, (3,), plant=robot.plant)
    f = act.dynamics(robot.plant.dynamics)
    prev = torch.tensor([[0.0, 1e-3, math.pi, 0.0]], dtype=torch.float64)
    after = torch.tensor([[0.0, -1e-3, math.pi, 0.0]], dtype=torch.float64)
    u = torch.zeros(1, 1, dtype=torch.float64)
    assert float(act.project(prev, after, u)[0, 1]) == 0.0
    assert float(f(act.project(prev, after, u), u)[0, 1]) == 0.0  # and stays at rest
    assert float(act.project(prev, after, torch.full((1, 1), 3.0, dtype=torch.float64))[0, 1]) == -1e-3


def test_stiction_and_torque_backlash_refuse_a_steering_servo():
    with pytest.raises(ValueError, match="stiction"):
        RigActuator(RigEffects(stiction=0.1), 2, 2, 1, (5,), position_input=True)


def test_a_calibration_study_continues_from_an_earlier_studys_trials():
    optuna = pytest.importorskip("optuna", reason="the calibrate extra (pip install .[calibrate]) is not installed")

    from gpbal.calibration import warm_tpe_sampler

    root = os.path.dirname(os.path.dirname(__file__))
    prior = os.path.join(root, "docs", "results", "twin_calibration_furuta.json")
    with open(prior) as fh:
        recorded = json.load(fh)
    study = optuna.create_study(sampler=warm_tpe_sampler("furuta", prior, seed=0, n_startup_trials=5))
    study.ask()
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == len(recorded["trials"])
    assert study.best_value == pytest.approx(recorded["best"]["objective"])
    assert study.best_params["+twin.eta"] == pytest.approx(recorded["best"]["twin"]["eta"])
    with pytest.raises(ValueError, match="prior"):
        warm_tpe_sampler("furuta", "no/such/file.json")


def test_ablation_table_has_a_row_per_twin_variant(tmp_path):
    from gpbal.twin_report import ablation

    for i, (ctrl, variant, scale) in enumerate([("eic", "paper_rig", 2.0), ("gpmpc", "paper_rig", 1.0),
                                                 ("eic", "paper_rig g=1,stiction=0", 2.0),
                                                 ("gpmpc", "paper_rig g=1,stiction=0", 0.5)]):
        per_run = {"rmse_theta_deg": [scale] * 4, "rmse_alpha_deg": [scale] * 4, "failed": [False] * 4}
        res = {"robot": "furuta", "controller": ctrl, "trajectory": "CompositeSine", "mismatch": variant,
               "n_runs": 4, "n_failed": 0, "per_run": per_run, "metrics": {},
               "metrics_pooled": {k: {"rms": scale, "std": 0.1} for k in ("rmse_theta_deg", "rmse_alpha_deg")}}
        (tmp_path / str(i)).mkdir()
        (tmp_path / str(i) / "results.json").write_text(json.dumps(res))
    md = ablation(str(tmp_path), n_boot=50)
    assert "| composite_sine | paper_rig | 2 ± 0.1 / 2 ± 0.1 | 1 ± 0.1 / 1 ± 0.1 | 0.50 [0.50, 0.50] |" in md
    assert "| paper_rig g=1,stiction=0 |" in md and "0.25 [0.25, 0.25]" in md


@pytest.mark.parametrize("robot_name, override, match", [
    ("bikebot", "+robot.plant.stiction=0.1", "stiction"),       # a position servo: stiction is a dead band
    ("cartpole", "+robot.plant.backlash=0.01", "motor_damping"),  # a torque-driven joint without a motor model
    ("bikebot", "robot.mismatch=paper_rig", None),               # the twins themselves pass
    ("furuta", "robot.mismatch=paper_rig", None),
])
def test_config_check_refuses_rig_effects_the_actuator_cannot_carry(robot_name, override, match):
    from hydra import compose, initialize_config_dir

    from gpbal.config.schema import register_configs, validate
    from gpbal.pipeline.precheck import check_buildable

    register_configs()
    conf = os.path.join(os.path.dirname(os.path.dirname(__file__)), "conf")
    with initialize_config_dir(config_dir=conf, version_base=None):
        cfg = compose("evaluate", overrides=[f"robot={robot_name}", override, "logger=none"])
    validate(cfg)
    if match is None:
        check_buildable(cfg)
    else:
        with pytest.raises(ValueError, match=match):
            check_buildable(cfg)


def test_rig_actuator_checks_need_no_torch():
    import subprocess
    import sys

    code = ("import sys\nfrom gpbal.robots import robot_definition\n"
            "try:\n    robot_definition('bikebot').parameters('none', plant={'stiction': 0.1})\n"
            "except ValueError as err:\n    print('refused:', err)\n"
            "print('torch loaded:', 'torch' in sys.modules)\n")
    root = os.path.dirname(os.path.dirname(__file__))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root,
                         env={**os.environ, "PYTHONPATH": root}).stdout
    assert "refused: robot.plant.stiction=0.1" in out
    assert "torch loaded: False" in out


def test_a_fall_costs_more_than_any_fall_free_distance_and_recorded_trials_rescore_alike():
    from gpbal.calibration import CellResult, objective, rescore, summarise

    paper = {"rmse_roll_deg": (2.3, 1.2)}
    far = CellResult("straight", {"rmse_roll_deg": {"rms": 0.23, "std": 0.12}}, 0, 96, paper)  # 10x off, upright
    near_but_fell = CellResult("sinusoid", {"rmse_roll_deg": {"rms": 2.3, "std": 1.2}}, 1, 96, paper)
    fell_twice = CellResult("straight", near_but_fell.stats, 2, 96, paper)
    assert objective([fell_twice]) > objective([near_but_fell]) > objective([far]) > 100
    for cells in ([far], [near_but_fell], [far, near_but_fell]):
        assert rescore(summarise(cells)) == pytest.approx(objective(cells))


def test_a_calibration_study_tries_an_enqueued_point_next_filled_from_the_preset():
    optuna = pytest.importorskip("optuna", reason="the calibrate extra (pip install .[calibrate]) is not installed")

    from gpbal.calibration import warm_tpe_sampler
    from gpbal.robots import robot_definition

    preset = robot_definition("bikebot").mismatch["paper_rig"]
    study = optuna.create_study(sampler=warm_tpe_sampler("bikebot", None, [{"alpha_bias_std": 0.02}], seed=0))
    first = study.ask()  # the first ask's trial exists before the sampler sees the study
    study.tell(first, 1.0)
    second = study.ask()
    assert second.system_attrs["fixed_params"]["+twin.alpha_bias_std"] == 0.02
    assert second.system_attrs["fixed_params"]["+twin.h_b"] == preset["h_b"]
    assert second.suggest_float("+twin.alpha_bias_std", 5e-4, 0.035, log=True) == 0.02
    with pytest.raises(ValueError, match="tau_c"):
        warm_tpe_sampler("bikebot", None, [{"tau_c": 0.1}])
    with pytest.raises(ValueError, match="alpha_bias_std=0.5"):
        warm_tpe_sampler("bikebot", None, [{"alpha_bias_std": 0.5}])


def test_a_refinement_preset_extends_its_parent_and_starts_at_the_preset():
    optuna = pytest.importorskip("optuna", reason="the calibrate extra (pip install .[calibrate]) is not installed")

    from gpbal.calibration import calibration_preset, enqueued_points, prior_trials
    from gpbal.robots import robot_definition

    refine = calibration_preset("bikebot_refine")
    parent = calibration_preset("bikebot")
    assert refine["robot"] == parent["robot"] == "bikebot"
    assert set(refine["hydra"]["sweeper"]["params"]) == set(parent["hydra"]["sweeper"]["params"])
    preset = robot_definition("bikebot").mismatch["paper_rig"]
    (point,) = enqueued_points("bikebot_refine", [{}])
    assert point["+twin.backlash"] == preset["backlash"] and point["+twin.alpha_bias_std"] == preset["alpha_bias_std"]
    root = os.path.dirname(os.path.dirname(__file__))
    prior = os.path.join(root, "docs", "results", "twin_calibration_bikebot_study3.json")
    with open(prior) as fh:
        recorded = json.load(fh)["trials"]
    assert len(prior_trials("bikebot", prior)) == len(recorded)
    # every earlier trial had other values of the effects the refinement holds fixed: none is one of its points
    assert prior_trials("bikebot_refine", prior) == [] and isinstance(prior_trials("bikebot", prior)[0],
                                                                      optuna.trial.FrozenTrial)
