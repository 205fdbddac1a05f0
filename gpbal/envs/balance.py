"""Gymnasium environments of the balance robots: :class:`BalanceEnv` (one robot) and :class:`BalanceVectorEnv`
(``B`` robots in one tensor, Gymnasium's vector API with next-step autoreset). Both step
:class:`~gpbal.envs.plant.BatchedPlant`, i.e. the plant code and integrator of :func:`gpbal.sim.engine.simulate`.

Spaces (``float64``), per robot (``m`` actuated, ``n`` unactuated coordinates):

- ``gpbal/Furuta-v0``: action ``[V_m]`` (V, +-10); observation ``[theta (rad), theta_dot (rad/s), alpha (rad),
  alpha_dot (rad/s), theta_d (rad), theta_d_dot (rad/s), theta_d_ddot (rad/s^2)]``, reference
  ``0.6 sin t + 0.4 sin 4t``.
- ``gpbal/Bikebot-v0``: action ``[steer (rad, +-0.6), v_c_dot (m/s^2)]``; observation ``[X, Y (m), X_dot, Y_dot
  (m/s), phi (rad), phi_dot (rad/s), X_d, Y_d (m), X_d_dot, Y_d_dot (m/s), X_d_ddot, Y_d_ddot (m/s^2)]``,
  reference the 3.8 m circle at 2 m/s.
- ``gpbal/CartPole-v0``: action ``[V_m]`` (V, +-10); observation ``[x_c (m), x_c_dot (m/s), alpha (rad),
  alpha_dot (rad/s), x_d (m), x_d_dot (m/s), x_d_ddot (m/s^2)]``, reference ``0.15 sin 2t``.

Reward, termination (``|alpha1| > pi / 2`` or a non-finite state) and truncation (``episode_length``): see
:mod:`gpbal.envs.plant`. Keyword arguments of ``gymnasium.make`` are :class:`~gpbal.envs.plant.EnvSettings`
fields plus ``trajectory``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gpbal.envs.plant import BatchedPlant, EnvSettings
from gpbal.trajectories import Trajectory


def _spaces(plant: BatchedPlant) -> tuple[spaces.Box, spaces.Box]:
    """Single-robot observation and action spaces."""
    robot = plant.robot
    obs = spaces.Box(-np.inf, np.inf, shape=(plant.obs_dim,), dtype=np.float64)
    act = spaces.Box(robot.u_low.numpy().astype(np.float64), robot.u_high.numpy().astype(np.float64),
                     dtype=np.float64)
    return obs, act


def _x0(options: dict | None, k: int) -> torch.Tensor | None:
    """``options["x0"]`` (``k x (2m+2n)`` or one state) as a tensor; None when absent."""
    if not options or options.get("x0") is None:
        return None
    return torch.as_tensor(np.asarray(options["x0"], dtype=np.float64)).reshape(k, -1)


class BalanceEnv(gym.Env):
    """One balance robot tracking its reference (module docstring). ``reset(options={"x0": x})`` starts at the
    paper-coordinate state ``x`` instead of a draw about the reference."""

    metadata = {"render_modes": []}

    def __init__(self, trajectory: Trajectory | None = None, **settings: Any) -> None:
        self.settings = EnvSettings(**settings)
        self.plant = BatchedPlant(self.settings, 1, trajectory)
        self.observation_space, self.action_space = _spaces(self.plant)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.plant.reset(torch.tensor([0]), self.np_random, _x0(options, 1))
        return self.plant.observe()[0].numpy(), {}

    def step(self, action):
        obs, reward, term, trunc = self.plant.step(torch.as_tensor(np.asarray(action, dtype=np.float64)))
        return obs[0].numpy(), float(reward[0]), bool(term[0]), bool(trunc[0]), {}


class BalanceVectorEnv(VectorEnv):
    """``num_envs`` robots stepped in one tensor; a copy whose episode ended is reset on the next ``step`` (its
    action ignored, reward 0), Gymnasium's next-step autoreset."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, trajectory: Trajectory | None = None, **settings: Any) -> None:
        self.settings = EnvSettings(**settings)
        self.plant = BatchedPlant(self.settings, num_envs, trajectory)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.plant)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._ended = torch.zeros(num_envs, dtype=torch.bool)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.plant.reset(torch.ones(self.num_envs, dtype=torch.bool), self.np_random, _x0(options, self.num_envs))
        self._ended[:] = False
        return self.plant.observe().numpy(), {}

    def step(self, actions):
        ended = self._ended.clone()
        obs, reward, term, trunc = self.plant.step(torch.as_tensor(np.asarray(actions, dtype=np.float64)))
        if bool(ended.any()):
            self.plant.reset(ended, self.np_random)
            obs = self.plant.observe()
            reward, term, trunc = reward.masked_fill(ended, 0.0), term & ~ended, trunc & ~ended
        self._ended = term | trunc
        return obs.numpy(), reward.numpy(), term.numpy(), trunc.numpy(), {}
