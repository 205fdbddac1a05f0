"""Sensors: what a controller is allowed to see of the plant.

``ideal`` returns the true state in paper coordinates. ``encoder`` is a pipeline of what a rig does to the
positions ``[theta1, alpha1]``: white noise (its own seed), quantisation to the robot's encoder resolution,
and velocities by first-order filtered backward differences of the quantised positions, computed at the
velocity rate: once per control step (the default), or at the encoder / servo rate (e.g. 1 kHz, as the
vendor's own controllers differentiate), in which case the engine feeds the sensor every plant sub-step and
the controller reads the latest estimate. :class:`EncoderSettings` configures it (``sim.encoder``).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.sim.sensor_settings import EncoderSettings, check_noise_std


class Sensor:
    """Ideal sensor; base class. ``reset`` once per batch, then one call per control step.

    A sensor with ``tracks_substeps`` also gets :meth:`track` after every plant sub-step (fast sampling).
    """

    tracks_substeps: bool = False

    def __init__(self, m: int, n: int) -> None:
        self.m, self.n = m, n

    def track(self, x: Tensor, h: float) -> None:
        """The true state ``x`` (``B x (2m+2n)``) after a plant sub-step of ``h`` seconds."""

    def reset(self, x0: Tensor) -> None:
        """Start a batch at true state ``x0`` (``B x (2m+2n)``)."""

    def __call__(self, x: Tensor) -> Tensor:
        """True state ``B x (2m+2n)`` -> measurement ``B x (2m+2n)``."""
        return x.clone()


class EncoderSensor(Sensor):
    """Noisy quantised positions, velocities from filtered differences at the control rate or at ``rate``.

    Args:
        m, n: robot dimensions.
        resolution: ``m + n`` position resolution per count (``[theta1..., alpha1...]``); 0 = exact.
        dt: sample period (s).
        cutoff: velocity low-pass cut-off (rad/s); the filter is ``v_k = v_{k-1} + a (dq/dt - v_{k-1})``
            with ``a = 1 - exp(-cutoff dt)``.
        noise_std: ``m + n`` standard deviations of white Gaussian noise added to the positions before they
            are quantised (electrical noise, vibration; default none).
        seed: seed of the noise generator (each ``reset`` restarts it, so a batch is reproducible).
        rate: sampling / differentiation rate (Hz) when faster than the calls; None: one sample per call.
    """

    def __init__(self, m: int, n: int, resolution: Tensor, dt: float, cutoff: float = 150.0,
                 noise_std: Tensor | None = None, seed: int = 0, rate: float | None = None) -> None:
        super().__init__(m, n)
        if resolution.numel() != m + n:
            raise ValueError(f"encoder resolution needs {m + n} entries, got {resolution.numel()}")
        if noise_std is not None:
            check_noise_std(noise_std.reshape(-1).tolist(), m, n)
        self.noise_std = noise_std
        self.seed = seed
        self._gen = torch.Generator()
        self.resolution = resolution
        self.tracks_substeps = rate is not None
        self.dt = 1.0 / rate if rate is not None else dt  # the differentiation period
        self.a = 1.0 - math.exp(-cutoff * self.dt)
        self._q_prev: Tensor | None = None
        self._v: Tensor | None = None
        self._first = True
        self._elapsed = 0.0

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
        self._elapsed = 0.0

    def _sample(self, x: Tensor) -> None:
        q = self._positions(x)
        self._v = self._v + self.a * ((q - self._q_prev) / self.dt - self._v)
        self._q_prev = q

    def track(self, x: Tensor, h: float) -> None:
        if not self.tracks_substeps:
            return
        ratio = self.dt / h
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(f"sim.encoder.rate={1 / self.dt:g} Hz: its period is not a whole multiple of the "
                             f"plant step {h} s")
        self._elapsed += h
        if self._elapsed >= self.dt * (1 - 1e-9):
            self._elapsed -= self.dt
            self._sample(x)

    def __call__(self, x: Tensor) -> Tensor:
        if self._q_prev is None:
            raise RuntimeError("EncoderSensor.reset must be called before the first measurement")
        m = self.m
        if self._first:  # the sample taken at reset: no difference to form yet
            self._first = False
        elif not self.tracks_substeps:  # fast sampling already took this instant's sample in track()
            self._sample(x)
        q = self._q_prev
        return torch.cat([q[:, :m], self._v[:, :m], q[:, m:], self._v[:, m:]], dim=1)


def make_sensor(kind: str, m: int, n: int, resolution: Tensor, dt: float,
                settings: EncoderSettings | None = None, seed: int = 0) -> Sensor:
    """Build the sensor ``kind`` (``ideal`` or ``encoder``, configured by ``settings``); ``seed`` seeds its noise
    unless ``settings.noise_seed`` is given (the run's root-derived evaluation seed, :mod:`gpbal.config.seeds`)."""
    if kind == "ideal":
        return Sensor(m, n)
    if kind == "encoder":
        st = settings or EncoderSettings()
        noise = None
        if st.noise_std is not None:
            noise = torch.tensor([float(v) for v in st.noise_std], dtype=torch.float64)
        res = resolution if st.quantize else torch.zeros_like(resolution)
        noise_seed = seed if st.noise_seed is None else st.noise_seed
        return EncoderSensor(m, n, res, dt, cutoff=st.cutoff, noise_std=noise, seed=noise_seed, rate=st.rate)
    raise ValueError(f"sim.sensor={kind!r} unknown; choose 'ideal' or 'encoder'")
