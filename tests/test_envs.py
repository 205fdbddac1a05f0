"""Gymnasium environments: the checker, equivalence with ``simulate``, termination / truncation, the vector env."""

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import gpbal.envs  # noqa: E402  (registers the ids)
from gpbal.control.base import Controller, ControlOutput  # noqa: E402
from gpbal.envs import ENV_IDS, EnvSettings  # noqa: E402
from gpbal.robots import make_robot  # noqa: E402
from gpbal.sim.engine import simulate  # noqa: E402
from gpbal.trajectories import CompositeSine  # noqa: E402


class Replay(Controller):
    """Plays back a fixed input sequence ``T x B x m``."""

    def __init__(self, u):
        self.u = u

    def reset(self, robot, trajectory, y0, dt):
        self.k, self.n = 0, robot.n

    def step(self, t, y):
        u = self.u[self.k]
        self.k += 1
        return ControlOutput(u=u, alpha_d=torch.zeros(y.shape[0], 2 * self.n))


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_passes(env_id):
    check_env(gym.make(env_id).unwrapped)


@pytest.mark.parametrize("env_id,mismatch", [("gpbal/Furuta-v0", "hardware"), ("gpbal/Bikebot-v0", "none"),
                                             ("gpbal/CartPole-v0", "vendor_gap")])
def test_env_and_simulate_give_the_same_trajectory(env_id, mismatch):
    env = gym.make(env_id, mismatch=mismatch).unwrapped
    robot = make_robot(env.plant.robot.name, mismatch)
    obs, _ = env.reset(seed=3)
    x_dim = robot.x_dim
    x0 = torch.as_tensor(obs[:x_dim])[None]
    T = 40
    g = torch.Generator().manual_seed(0)
    lo, hi = robot.u_low, robot.u_high
    u = lo + (hi - lo) * torch.rand(T, 1, robot.m, generator=g)
    if robot.name == "bikebot":
        u = 0.05 * u  # small steering keeps the bike up for the whole window
    ro = simulate(robot, Replay(u), env.plant.trajectory, robot.from_x(x0), T * 0.02, progress=False)
    states = [obs[:x_dim]]
    for k in range(T - 1):
        obs, _, term, trunc, _ = env.step(u[k, 0].numpy())
        assert not trunc
        if term:  # the open-loop plant fell: simulate froze the run at the same step
            assert ro.failed[0] and ro.fail_time[0] == pytest.approx((k + 1) * 0.02)
            break
        states.append(obs[:x_dim])
        np.testing.assert_allclose(obs[x_dim:x_dim + robot.m], ro.reference[0, k + 1, : robot.m], atol=1e-12)
    assert len(states) >= 20
    np.testing.assert_allclose(np.stack(states), ro.state[0, : len(states)], rtol=1e-12, atol=1e-12)


def test_fall_terminates_with_the_penalty_and_length_truncates():
    env = gym.make("gpbal/CartPole-v0", episode_length=0.2, fall_penalty=50.0).unwrapped
    env.reset(seed=0, options={"x0": [0.0, 0.0, 1.55, 5.0]})  # about to pass pi / 2
    _, reward, term, trunc, _ = env.step(np.zeros(1))
    assert term and not trunc and reward < -50.0
    env.reset(seed=0, options={"x0": [0.0, 0.3, 0.0, 0.0]})
    ends = [env.step(np.zeros(1))[3] for _ in range(10)]
    assert ends == [False] * 9 + [True]


def test_vector_env_steps_and_autoresets_like_single_envs():
    B = 4
    venv = gym.make_vec("gpbal/CartPole-v0", num_envs=B, vectorization_mode="vector_entry_point",
                        episode_length=0.1)
    x0 = np.zeros((B, 4))
    x0[:, 1] = 0.3
    x0[0, 2:] = [1.55, 5.0]  # robot 0 falls on the first step
    obs, _ = venv.reset(seed=0, options={"x0": x0})
    single = gym.make("gpbal/CartPole-v0", episode_length=0.1).unwrapped
    single.reset(options={"x0": x0[1]})
    a = np.linspace(-1, 1, B)[:, None]
    obs, rew, term, trunc, _ = venv.step(a)
    s_obs, s_rew, _, _, _ = single.step(a[1])
    np.testing.assert_allclose(obs[1], s_obs, rtol=1e-12)
    assert rew[1] == pytest.approx(s_rew, rel=1e-12)
    assert term.tolist() == [True, False, False, False]
    obs, rew, term, trunc, _ = venv.step(a)  # robot 0 is reset: reward 0, a fresh start near the reference
    assert rew[0] == 0.0 and abs(obs[0, 2]) < 0.5
    for _ in range(3):
        obs, rew, term, trunc, _ = venv.step(a)
    assert trunc[1:].all() and not trunc[0]


def test_bad_settings_named():
    with pytest.raises(ValueError, match="robot='nope'"):
        EnvSettings(robot="nope")
    with pytest.raises(ValueError, match="episode_length"):
        EnvSettings(episode_length=-1.0)
    with pytest.raises(ValueError, match="x0_std"):
        gym.make("gpbal/Furuta-v0", x0_std=(0.1, 0.1))
    with pytest.raises(ValueError, match="trajectory"):
        gym.make("gpbal/Furuta-v0", trajectory=gpbal.trajectories.Circle())
    assert isinstance(gym.make("gpbal/Furuta-v0", trajectory=CompositeSine()).unwrapped.plant.trajectory,
                      CompositeSine)
