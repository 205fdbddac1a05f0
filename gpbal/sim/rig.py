"""Rig effects the engine applies around a robot's plant: what a real test bench adds to the rigid-body model.

A robot carries one :class:`RigEffects` (``robot.rig``, set by its mismatch preset, e.g.
``robot.mismatch=paper_rig``; every field can be overridden via ``robot.plant.<name>``). All defaults are
"off", and a robot with the default rig integrates bit-identically to one without.

The chain, per control step (the controller's ``u`` already saturated by ``Robot.clip_input``):

1. amplifier / motor **deadzone** on the balance input ``u_d``: ``sign(u) max(|u| - deadzone, 0)``;
2. the engine's whole-period actuation delay (``robot.delay_s``);
3. per plant sub-step: a first-order **actuator lag** of time constant ``lag_s`` on ``u_d`` (steering servo
   bandwidth ``1 / (2 pi lag_s)`` Hz), then the **input disturbances**: Ornstein-Uhlenbeck processes of standard
   deviation ``ud_dist_std`` (on ``u_d``; Furuta: a base torque referred to volts) and ``uf_dist_std`` (on
   ``u_f``; bikebot: the speed loop's acceleration error), correlation time ``dist_tau``;
4. in the plant: a random **acceleration on the internal subsystem** ``alpha2_dot`` (``alpha_dist_std``, rad/s^2,
   same correlation time: cable drag / air on the pendulum, wind and ground unevenness on a bike's roll);
5. in the measurement: a per-run constant **bias** of the measured ``alpha1`` (``alpha_bias_std``: the encoder's
   upright zero set by hand, an IMU's mounting / bias) and white **noise** (``alpha_noise_std``), both before the
   robot's sensor (quantisation, filtered differences) sees the positions.

Random effects draw from one generator seeded with ``seed``: a batch is reproducible, and each of its runs gets its
own realisation (the run-to-run spread of a rig).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.sim.rig_effects import RIG_FIELDS, RigEffects, split_rig
from gpbal.sim.sensors import Sensor

__all__ = ["RigEffects", "RigActuator", "RigSensor", "RIG_FIELDS", "split_rig"]


class RigActuator:
    """The input chain and the internal-subsystem disturbance of one batch (state: lag, disturbances).

    Args:
        rig: the effects. B: batch size. m, n: robot dimensions. alpha_rate_index: column of ``alpha2`` (``n``
        entries) in the plant's internal state. dtype: the state's dtype.
    """

    def __init__(self, rig: RigEffects, B: int, m: int, n: int, alpha_rate_index: tuple[int, ...],
                 dtype: torch.dtype = torch.float64) -> None:
        self.rig, self.B, self.m, self.n = rig, B, m, n
        self.alpha_rate_index = list(alpha_rate_index)
        self.gen = torch.Generator().manual_seed(rig.seed)
        self.dtype = dtype
        self._lag: Tensor | None = None  # B x n, the actuator's output
        std = torch.tensor([rig.ud_dist_std] * n + [rig.uf_dist_std] * (m - n) + [rig.alpha_dist_std] * n,
                           dtype=dtype)
        self.std = std
        self.d = std * torch.randn(B, m + n, generator=self.gen, dtype=dtype)  # stationary start

    def command(self, u: Tensor) -> Tensor:
        """Deadzone on ``u_d`` (``B x m`` -> ``B x m``)."""
        dz = self.rig.deadzone
        if dz <= 0:
            return u
        n = self.n
        ud = u[:, :n]
        ud = torch.sign(ud) * (ud.abs() - dz).clamp_min(0.0)
        return torch.cat([ud, u[:, n:]], dim=1)

    def advance(self, dt: float) -> None:
        """Advance the disturbances by one control period (exact OU step)."""
        if not bool((self.std > 0).any()):
            return
        a = math.exp(-dt / self.rig.dist_tau)
        xi = torch.randn(self.B, self.m + self.n, generator=self.gen, dtype=self.dtype)
        self.d = a * self.d + math.sqrt(1 - a * a) * self.std * xi

    def substep(self, u: Tensor, h: float) -> Tensor:
        """The input the plant receives over a sub-step of ``h`` s for the held command ``u`` (``B x m``)."""
        n = self.n
        if self.rig.lag_s > 0:
            if self._lag is None:
                self._lag = torch.zeros_like(u[:, :n])
            k = 1.0 - math.exp(-h / self.rig.lag_s)
            self._lag = self._lag + k * (u[:, :n] - self._lag)
            u = torch.cat([self._lag, u[:, n:]], dim=1)
        if bool((self.std[: self.m] > 0).any()):
            u = u + self.d[:, : self.m]
        return u

    def dynamics(self, f):
        """``f(s, u)`` plus the disturbance acceleration on ``alpha2_dot`` (the plant's internal state)."""
        if self.rig.alpha_dist_std <= 0:
            return f
        idx = self.alpha_rate_index

        def disturbed(s: Tensor, u: Tensor) -> Tensor:
            ds = f(s, u).clone()
            ds[:, idx] = ds[:, idx] + self.d[:, self.m :]
            return ds

        return disturbed


class RigSensor(Sensor):
    """Bias and noise on the measured ``alpha1`` before the robot's own sensor ``inner`` sees the positions."""

    def __init__(self, inner: Sensor, rig: RigEffects, m: int, n: int) -> None:
        super().__init__(m, n)
        self.inner, self.rig = inner, rig
        self.tracks_substeps = inner.tracks_substeps
        self.gen = torch.Generator()
        self.bias: Tensor | None = None

    def _corrupt(self, x: Tensor) -> Tensor:
        m, n = self.m, self.n
        x = x.clone()
        a = x[:, 2 * m : 2 * m + n] + self.bias.to(x)
        if self.rig.alpha_noise_std > 0:
            a = a + self.rig.alpha_noise_std * torch.randn(a.shape, generator=self.gen, dtype=x.dtype)
        x[:, 2 * m : 2 * m + n] = a
        return x

    def reset(self, x0: Tensor) -> None:
        self.gen.manual_seed(self.rig.seed + 1)  # its own stream: the disturbances do not shift it
        self.bias = self.rig.alpha_bias_std * torch.randn(x0.shape[0], self.n, generator=self.gen, dtype=x0.dtype)
        self.inner.reset(self._corrupt(x0))

    def track(self, x: Tensor, h: float) -> None:
        self.inner.track(self._corrupt(x), h)

    def __call__(self, x: Tensor) -> Tensor:
        if self.bias is None:
            raise RuntimeError("RigSensor.reset must be called before the first measurement")
        return self.inner(self._corrupt(x))
