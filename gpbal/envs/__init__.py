"""Gymnasium environments of the balance robots (``pip install gpbal[envs]``)::

    import gymnasium, gpbal.envs
    env = gymnasium.make("gpbal/Furuta-v0")                   # also Bikebot-v0, CartPole-v0
    envs = gymnasium.make_vec("gpbal/CartPole-v0", num_envs=1024, vectorization_mode="vector_entry_point")

Importing this package registers the ids; spaces, reward and termination are documented in
:mod:`gpbal.envs.balance` and :mod:`gpbal.envs.plant`.
"""

from __future__ import annotations

import gymnasium as gym

from gpbal.envs.balance import BalanceEnv, BalanceVectorEnv
from gpbal.envs.plant import BatchedPlant, EnvSettings

#: registered id -> robot name
ENV_IDS: dict[str, str] = {"gpbal/Furuta-v0": "furuta", "gpbal/Bikebot-v0": "bikebot",
                           "gpbal/CartPole-v0": "cartpole"}

for _id, _robot in ENV_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point="gpbal.envs.balance:BalanceEnv",
                     vector_entry_point="gpbal.envs.balance:BalanceVectorEnv", kwargs={"robot": _robot})

__all__ = ["ENV_IDS", "BalanceEnv", "BalanceVectorEnv", "BatchedPlant", "EnvSettings"]
