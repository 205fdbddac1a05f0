"""Initial conditions: on the reference at t = 0, upright, perturbed per run."""

from __future__ import annotations

import torch
from torch import Tensor

from gpbal.robots.base import Robot
from gpbal.robots.definition import check_x0_std
from gpbal.trajectories import Trajectory


def initial_states(robot: Robot, trajectory: Trajectory, x0_std: list[float] | None = None, n_runs: int = 8,
                   seeds: list[int] = (0,)) -> tuple[Tensor, Tensor]:
    """Perturbed initial internal states for ``n_runs`` runs per seed, all seeds in one batch.

    The nominal start is ``x = [theta_1d(0), theta_2d(0), 0, 0]``; each run adds ``N(0, diag(x0_std)^2)`` drawn
    from a generator seeded with its seed, so the same seed gives the same initial conditions whatever else
    is in the batch. ``x0_std`` (``2m+2n``, paper coordinates) defaults to the robot's own ``robot.x0_std``.

    Returns:
        ``s0`` (``B x S``, ``B = n_runs * len(seeds)``) and the seed of each run (``B``).
    """
    std = torch.tensor(list(robot.x0_std if x0_std is None else x0_std), dtype=torch.float64)
    check_x0_std(std.numel(), robot.name, robot.x_dim)
    ref = trajectory(torch.zeros(1, 1, dtype=torch.float64))
    base = torch.zeros(robot.x_dim, dtype=torch.float64)
    base[: robot.m], base[robot.m : 2 * robot.m] = ref.pos[0, 0], ref.vel[0, 0]
    xs, run_seeds = [], []
    for seed in seeds:
        g = torch.Generator().manual_seed(int(seed))
        xs.append(base + std * torch.randn(n_runs, robot.x_dim, generator=g, dtype=torch.float64))
        run_seeds += [int(seed)] * n_runs
    x0 = torch.cat(xs)
    return robot.from_x(x0), torch.tensor(run_seeds)
