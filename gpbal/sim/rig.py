"""Rig effects the engine applies around a robot's plant: what a real test bench adds to the rigid-body model.

A robot carries one :class:`RigEffects` (``robot.rig``, set by its mismatch preset, e.g.
``robot.mismatch=paper_rig``; every field can be overridden via ``robot.plant.<name>``). All defaults are
"off", and a robot with the default rig integrates bit-identically to one without.

The chain, per control step (the controller's ``u`` already saturated by ``Robot.clip_input``):

1. amplifier / motor **deadzone** on the balance input ``u_d``: ``sign(u) max(|u| - deadzone, 0)``;
2. the engine's whole-period actuation delay (``robot.delay_s``);
3. per plant sub-step: a first-order **actuator lag** of time constant ``lag_s`` on ``u_d`` (steering servo
   bandwidth ``1 / (2 pi lag_s)`` Hz), then **gearbox backlash** of total play ``backlash`` (below), then the
   **input disturbances**: Ornstein-Uhlenbeck processes of standard deviation ``ud_dist_std`` (on ``u_d``; Furuta:
   a base torque referred to volts) and ``uf_dist_std`` (on ``u_f``; bikebot: the speed loop's acceleration
   error), correlation time ``dist_tau``;
4. in the plant: a random **acceleration on the internal subsystem** ``alpha2_dot`` (``alpha_dist_std``, rad/s^2,
   same correlation time: cable drag / air on the pendulum, wind and ground unevenness on a bike's roll), and
   **stiction** of the actuated joint (below);
5. in the measurement: a per-run constant **bias** of the measured ``alpha1`` (``alpha_bias_std``: the encoder's
   upright zero set by hand, an IMU's mounting / bias) and white **noise** (``alpha_noise_std``), both before the
   robot's sensor (quantisation, filtered differences) sees the positions.

Backlash depends on what ``u_d`` commands (``Robot.position_input``). A position-commanded actuator (the bikebot's
steering servo) drives the load through a play of width ``backlash`` (rad): the load angle ``y`` follows the
command ``u`` only when the play is taken up, ``y <- clamp(y, u - b/2, u + b/2)`` (a dead band at every reversal).
A torque-driven joint (the Furuta's SRV02: voltage -> motor -> 70:1 gears -> arm) has a gap of ``backlash`` rad at
the load between the gear teeth: in contact (the gap closed on the side the motor pushes to) the plant gets the
motor's torque; otherwise none (the input is replaced by the one giving zero torque at the arm's speed,
``plant.inverse_actuation(theta_dot, 0)``), while the motor side, of negligible inertia against the arm's, crosses
the gap at ``tau / c``: the torque it would exert over its speed-torque slope ``c = plant.motor_damping``
(back-EMF and viscous damping, N m s/rad).

Stiction (Karnopp's stick-slip model; torque-driven one-input robots): the joint at rest stays at rest while the
torque the motor applies beyond what holds it still is below the breakaway level ``stiction`` (input units: the
breakaway voltage on the Furuta). At rest the engine replaces ``u_d`` by the holding input ``u*`` (``theta_ddot = 0``;
the plant is affine in ``u_d``, so ``u*`` comes from two evaluations) when ``|u_d - u*| <= stiction``; a sub-step
across which ``theta_dot`` changes sign ends at rest (``theta_dot = 0``) if the breakaway is not exceeded there.
Moving, the plant's own Coulomb friction ``tau_c`` acts.

Random effects draw from one generator seeded with ``seed``: a batch is reproducible, and each of its runs gets its
own realisation (the run-to-run spread of a rig).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.sim.rig_effects import RIG_FIELDS, RigEffects, check_actuator, split_rig
from gpbal.sim.sensors import Sensor

__all__ = ["RigEffects", "RigActuator", "RigSensor", "RIG_FIELDS", "split_rig"]


class RigActuator:
    """The input chain and the plant-side effects of one batch (state: lag, backlash, disturbances).

    Args:
        rig: the effects. B: batch size. m, n: robot dimensions. alpha_rate_index: column of ``alpha2`` (``n``
        entries) in the plant's internal state. dtype: the state's dtype. plant: the plant model (needed by
        stiction and by a torque-driven joint's backlash). position_input: ``u_d`` commands a position
        (``Robot.position_input``). theta_rate_index: column of the actuated joint's speed in the internal state
        (stiction, torque-driven backlash; one-input robots).
    """

    def __init__(self, rig: RigEffects, B: int, m: int, n: int, alpha_rate_index: tuple[int, ...],
                 dtype: torch.dtype = torch.float64, plant=None, position_input: bool = False,
                 theta_rate_index: int = 1) -> None:
        self.rig, self.B, self.m, self.n = rig, B, m, n
        self.alpha_rate_index = list(alpha_rate_index)
        self.gen = torch.Generator().manual_seed(rig.seed)
        self.dtype = dtype
        self.plant, self.position_input, self.ti = plant, position_input, theta_rate_index
        needs_joint = rig.stiction > 0 or (rig.backlash > 0 and not position_input)
        if needs_joint and plant is None:
            raise ValueError("stiction / torque-driven backlash need the plant model (RigActuator(plant=...))")
        check_actuator(rig, m, position_input, hasattr(plant, "motor_damping"))
        self._lag: Tensor | None = None  # B x n, the actuator's output
        self._play: Tensor | None = None  # position input: B x n, the load's angle; torque: B, the gap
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

    def substep(self, u: Tensor, h: float, s: Tensor | None = None) -> Tensor:
        """The input the plant receives over a sub-step of ``h`` s for the held command ``u`` (``B x m``) from the
        internal state ``s`` (``B x S``; needed by a torque-driven joint's backlash)."""
        n = self.n
        if self.rig.lag_s > 0:
            if self._lag is None:
                self._lag = torch.zeros_like(u[:, :n])
            k = 1.0 - math.exp(-h / self.rig.lag_s)
            self._lag = self._lag + k * (u[:, :n] - self._lag)
            u = torch.cat([self._lag, u[:, n:]], dim=1)
        if self.rig.backlash > 0:
            u = self._backlash(u, h, s)
        if bool((self.std[: self.m] > 0).any()):
            u = u + self.d[:, : self.m]
        return u

    def _backlash(self, u: Tensor, h: float, s: Tensor | None) -> Tensor:
        half = 0.5 * self.rig.backlash
        n = self.n
        if self.position_input:  # the play operator
            self._play = u[:, :n].clone() if self._play is None else torch.minimum(
                torch.maximum(self._play, u[:, :n] - half), u[:, :n] + half)
            return torch.cat([self._play, u[:, n:]], dim=1)
        if s is None:
            raise ValueError("a torque-driven joint's backlash needs the state: substep(u, h, s)")
        if self._play is None:
            self._play = torch.zeros(u.shape[0], dtype=u.dtype)  # the gap starts centred
        th_d = s[:, self.ti]
        tau = self.plant.actuation(th_d, u[:, 0])
        engaged = ((self._play >= half) & (tau >= 0)) | ((self._play <= -half) & (tau <= 0))
        self._play = torch.where(engaged, self._play,
                                 (self._play + h * tau / self.plant.motor_damping).clamp(-half, half))
        free = self.plant.inverse_actuation(th_d, torch.zeros_like(th_d))
        return torch.where(engaged[:, None], u, free[:, None])

    def _holding_input(self, f, s: Tensor, u: Tensor, ds: Tensor) -> Tensor:
        """``u*`` (``B``): the ``u_d`` that gives ``theta_ddot = 0`` at ``s`` (the plant is affine in ``u_d``)."""
        a0 = ds[:, self.ti]
        a1 = f(s, u + torch.ones_like(u))[:, self.ti]
        return u[:, 0] - a0 / (a1 - a0)

    def dynamics(self, f):
        """``f(s, u)`` plus the disturbance acceleration on ``alpha2_dot`` and the joint's stiction."""
        if self.rig.alpha_dist_std > 0:
            idx, plain = self.alpha_rate_index, f

            def disturbed(s: Tensor, u: Tensor) -> Tensor:
                ds = plain(s, u).clone()
                ds[:, idx] = ds[:, idx] + self.d[:, self.m :]
                return ds

            f = disturbed
        self._moving = moving = f
        if self.rig.stiction <= 0:
            return f

        def sticky(s: Tensor, u: Tensor) -> Tensor:
            ds = moving(s, u)
            rest = s[:, self.ti] == 0  # exactly: set by project() (or an initial state at rest)
            if not bool(rest.any()):
                return ds
            hold = self._holding_input(moving, s, u, ds)
            stick = rest & ((u[:, 0] - hold).abs() <= self.rig.stiction)
            if not bool(stick.any()):
                return ds
            held = moving(s, torch.cat([hold[:, None], u[:, 1:]], dim=1))
            held[:, self.ti] = 0.0  # u* is exact up to rounding; at rest it must stay at rest exactly
            return torch.where(stick[:, None], held, ds)

        return sticky

    def project(self, s_prev: Tensor, s_next: Tensor, u: Tensor) -> Tensor:
        """End a sub-step across which the joint's speed changed sign at rest if the breakaway is not exceeded
        (after :meth:`dynamics`; ``u`` the sub-step's input)."""
        if self.rig.stiction <= 0:
            return s_next
        crossed = s_prev[:, self.ti] * s_next[:, self.ti] < 0
        if not bool(crossed.any()):
            return s_next
        rest = s_next.clone()
        rest[:, self.ti] = 0.0
        hold = self._holding_input(self._moving, rest, u, self._moving(rest, u))
        stick = crossed & ((u[:, 0] - hold).abs() <= self.rig.stiction)
        return torch.where(stick[:, None], rest, s_next)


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
