"""Closed-loop engine: failures frozen and counted, batching, ZOH delay, EIC stabilises the Furuta."""

import math

import numpy as np
import pytest
import torch

from gpbal.control.base import Controller, ControlOutput
from gpbal.control.eic import EICController
from gpbal.metrics import aggregate, per_run_metrics
from gpbal.robots.furuta import Furuta
from gpbal.sim.engine import simulate, substeps_for
from gpbal.sim.initial import initial_states
from gpbal.sim.sensors import EncoderSensor
from gpbal.trajectories import CompositeSine, SquareWave, Stationary


class ZeroInput(Controller):
    def reset(self, robot, trajectory, y0, dt):
        self.n = robot.n

    def step(self, t, y):
        return ControlOutput(u=torch.zeros(y.shape[0], 1), alpha_d=torch.zeros(y.shape[0], 2 * self.n))


def test_uncontrolled_pendulum_falls_and_is_frozen():
    robot = Furuta()
    s0 = torch.tensor([[0.0, 0.0, 0.05, 0.0], [0.0, 0.0, -0.05, 0.0]])
    ro = simulate(robot, ZeroInput(), Stationary(1), s0, duration=3.0, progress=False)
    assert ro.failed.all()
    assert np.all(ro.fail_time > 0.2) and np.all(ro.fail_time < 2.0)
    # frozen after the fall: the state no longer changes
    k = int(np.ceil(ro.fail_time[0] / 0.02)) + 1
    assert np.allclose(ro.state[0, k:], ro.state[0, k])
    assert abs(ro.state[0, k, 2]) > math.pi / 2
    # metrics keep the failure count and exclude the run from the means
    agg = aggregate(per_run_metrics(robot, ro), ro.failed)
    assert math.isnan(agg["rmse_theta_deg"]["mean"])


def test_substeps_must_divide():
    assert substeps_for(0.02, 0.001) == 20
    with pytest.raises(ValueError, match="sim.dt=0.0215"):
        substeps_for(0.0215, 0.001)


def test_batched_equals_separate():
    robot = Furuta()
    traj = CompositeSine()
    s0, _ = initial_states(robot, traj, [0.05, 0.05, 0.03, 0.05], n_runs=3, seeds=[1])
    together = simulate(robot, EICController(), traj, s0, duration=1.0, progress=False)
    for b in range(3):
        alone = simulate(robot, EICController(), traj, s0[b : b + 1], duration=1.0, progress=False)
        np.testing.assert_allclose(alone.state[0], together.state[b], rtol=1e-10, atol=1e-12)


def test_initial_states_reproducible_per_seed():
    robot = Furuta()
    a, seeds_a = initial_states(robot, CompositeSine(), [0.1] * 4, n_runs=4, seeds=[3, 5])
    b, _ = initial_states(robot, CompositeSine(), [0.1] * 4, n_runs=4, seeds=[5])
    assert torch.equal(a[4:], b) and seeds_a.tolist() == [3] * 4 + [5] * 4
    with pytest.raises(ValueError, match="x0_std"):
        initial_states(robot, CompositeSine(), [0.1] * 3, n_runs=1, seeds=[0])


@pytest.mark.parametrize("mismatch,traj,max_theta", [
    ("none", CompositeSine(), 12.0),
    ("vendor_gap", CompositeSine(), 30.0),
    ("none", SquareWave(), 30.0),
])
def test_eic_stabilises_perturbed_batch(mismatch, traj, max_theta):
    robot = Furuta(mismatch=mismatch)
    s0, _ = initial_states(robot, traj, [0.05, 0.05, 0.03, 0.05], n_runs=8, seeds=[0])
    ro = simulate(robot, EICController(), traj, s0, duration=6.0, progress=False)
    assert not ro.failed.any()
    agg = aggregate(per_run_metrics(robot, ro), ro.failed)
    assert 1.0 < agg["rmse_theta_deg"]["mean"] < max_theta
    assert agg["rmse_alpha_deg"]["mean"] < 15.0


def test_encoder_sensor_quantises_and_differentiates():
    res = torch.tensor([2 * math.pi / 4096] * 2)
    sensor = EncoderSensor(1, 1, res, dt=0.01, cutoff=1e6)  # no filtering: plain backward difference
    x0 = torch.tensor([[0.0, 1.0, 0.0, 0.0]])
    sensor.reset(x0)
    y0 = sensor(x0)
    assert torch.equal(y0[:, 1], x0[:, 1])  # initial velocity known
    x1 = torch.tensor([[0.0105, 1.0, 0.00101, 0.0]])
    y1 = sensor(x1)
    assert abs(float(y1[0, 0]) / float(res[0]) - round(float(y1[0, 0]) / float(res[0]))) < 1e-9
    assert abs(float(y1[0, 0]) - 0.0105) <= float(res[0]) / 2
    assert abs(float(y1[0, 1]) - float(y1[0, 0]) / 0.01) < 1e-9


def test_encoder_sensor_noise_has_its_std_and_restarts_with_reset():
    std = torch.tensor([1e-3, 3e-3])
    sensor = EncoderSensor(1, 1, torch.zeros(2), dt=0.01, noise_std=std, seed=3)
    x = torch.zeros(20000, 4)
    sensor.reset(x)
    y = sensor(x)
    torch.testing.assert_close(y[:, [0, 2]].std(0), std, rtol=0.03, atol=0)
    torch.testing.assert_close(y[:, [0, 2]].mean(0), torch.zeros(2), rtol=0, atol=1e-4)
    sensor.reset(x)
    assert torch.equal(sensor(x), y)  # the same noise after a reset: a batch is reproducible
    with pytest.raises(ValueError, match="noise_std needs 2 entries >= 0"):
        EncoderSensor(1, 1, torch.zeros(2), dt=0.01, noise_std=torch.tensor([-1.0, 0.0]))


def test_actuation_delay_shifts_input():
    robot = Furuta(mismatch="hardware")
    assert robot.delay_s == 0.02
    s0 = torch.zeros(1, 4)
    ro = simulate(robot, EICController(), CompositeSine(), s0, duration=0.2, progress=False)
    assert np.all(ro.u[0, 0] == 0.0)  # the first period still holds the initial (zero) input


def test_steady_rmse_covers_the_final_window_only():
    """A position error of 0.1 rad before the steady window and 0.02 rad in it (final half of 10 samples): the
    steady RMS is 0.02 rad in degrees, the whole-run RMS mixes both; a run that fell in the first half has none."""
    from gpbal.sim.engine import Rollout

    T, B = 10, 2
    t = np.arange(T) * 0.02
    state = np.zeros((B, T, 4))
    state[:, :5, 0], state[:, 5:, 0] = 0.1, 0.02
    state[:, 5:, 2] = 0.01
    zeros = np.zeros((B, T, 2))
    ro = Rollout(t=t, state=state, measured=state, reference=zeros, reference_acc=np.zeros((B, T, 1)),
                 alpha_d=zeros, u=np.zeros((B, T, 1)), failed=np.array([False, True]),
                 fail_time=np.array([np.nan, 0.05]))
    runs = per_run_metrics(Furuta(), ro, steady_fraction=0.5)
    assert runs["steady_rmse_theta_deg"][0] == pytest.approx(math.degrees(0.02))
    assert runs["steady_rmse_alpha_deg"][0] == pytest.approx(math.degrees(0.01))
    assert runs["rmse_theta_deg"][0] == pytest.approx(math.degrees(math.sqrt((0.1**2 + 0.02**2) / 2)))
    assert math.isnan(runs["steady_rmse_theta_deg"][1])
