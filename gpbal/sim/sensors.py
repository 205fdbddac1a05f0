"""Sensors: what a controller is allowed to see of the plant.

``ideal`` returns the true state in paper coordinates. ``encoder`` quantises the positions
``[theta1, alpha1]`` to the robot's encoder resolution and replaces the velocities by first-order filtered
backward differences of the quantised positions, as a real-time loop on the hardware would compute them.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


class Sensor:
    """Ideal sensor; base class. ``reset`` once per batch, then one call per control step."""

    def __init__(self, m: int, n: int) -> None:
        self.m, self.n = m, n

    def reset(self, x0: Tensor) -> None:
        """Start a batch at true state ``x0`` (``B x (2m+2n)``)."""

    def __call__(self, x: Tensor) -> Tensor:
        """True state ``B x (2m+2n)`` -> measurement ``B x (2m+2n)``."""
        return x.clone()


class EncoderSensor(Sensor):
    """Quantised positions, velocities from filtered differences at the control rate.

    Args:
        m, n: robot dimensions.
        resolution: ``m + n`` position resolution per count (``[theta1..., alpha1...]``); 0 = exact.
        dt: sample period (s).
        cutoff: velocity low-pass cut-off (rad/s); the filter is ``v_k = v_{k-1} + a (dq/dt - v_{k-1})``
            with ``a = 1 - exp(-cutoff dt)``.
        noise_std: ``m + n`` standard deviations of white Gaussian noise added to the positions before they
            are quantised (electrical noise, vibration; default none).
        seed: seed of the noise generator (each ``reset`` restarts it, so a batch is reproducible).
    """

    def __init__(self, m: int, n: int, resolution: Tensor, dt: float, cutoff: float = 150.0,
                 noise_std: Tensor | None = None, seed: int = 0) -> None:
        super().__init__(m, n)
        if resolution.numel() != m + n:
            raise ValueError(f"encoder resolution needs {m + n} entries, got {resolution.numel()}")
        if noise_std is not None and (noise_std.numel() != m + n or bool((noise_std < 0).any())):
            raise ValueError(f"sensor noise_std needs {m + n} entries >= 0, got {noise_std.tolist()}")
        self.noise_std = noise_std
        self.seed = seed
        self._gen = torch.Generator()
        self.resolution = resolution
        self.dt = dt
        self.a = 1.0 - math.exp(-cutoff * dt)
        self._q_prev: Tensor | None = None
        self._v: Tensor | None = None
        self._first = True

    def _positions(self, x: Tensor) -> Tensor:
        m, n = self.m, self.n
        q = torch.cat([x[:, :m], x[:, 2 * m : 2 * m + n]], dim=1)
        if self.noise_std is not None:
            q = q + self.noise_std.to(q) * torch.randn(q.shape, generator=self._gen, dtype=q.dtype)
        res = self.resolution.to(q)
        return torch.where(res > 0, torch.round(q / res.clamp_min(1e-30)) * res, q)

    def reset(self, x0: Tensor) -> None:
        m, n = self.m, self.n
        self._gen.manual_seed(self.seed)
        self._q_prev = self._positions(x0)
        # The loop starts from a known state: velocities initialised to the true ones.
        self._v = torch.cat([x0[:, m : 2 * m], x0[:, 2 * m + n :]], dim=1).clone()
        self._first = True

    def __call__(self, x: Tensor) -> Tensor:
        if self._q_prev is None:
            raise RuntimeError("EncoderSensor.reset must be called before the first measurement")
        m = self.m
        q = self._positions(x)
        if self._first:  # the sample taken at reset: no difference to form yet
            self._first = False
        else:
            self._v = self._v + self.a * ((q - self._q_prev) / self.dt - self._v)
        self._q_prev = q
        return torch.cat([q[:, :m], self._v[:, :m], q[:, m:], self._v[:, m:]], dim=1)


def make_sensor(kind: str, m: int, n: int, resolution: Tensor, dt: float, seed: int = 0) -> Sensor:
    """Build the sensor ``kind`` (``ideal`` or ``encoder``; ``seed`` seeds any noise it adds)."""
    if kind == "ideal":
        return Sensor(m, n)
    if kind == "encoder":
        return EncoderSensor(m, n, resolution, dt, seed=seed)
    raise ValueError(f"sim.sensor={kind!r} unknown; choose 'ideal' or 'encoder'")
