"""Autonomous bikebot (single-track robot), paper Section VI-A and Appendix II.B, (63)-(65).

Internal plant state ``s = [X, Y, psi, v_c, phi, phi_dot]`` (``B x 6``): rear-contact position, yaw, rear
speed, roll and roll rate. Input ``u = [u_d, u_f] = [steer, v_c_dot]`` (``B x 2``). Paper coordinates
(m = 2, n = 1)::

    x = [X, Y, X_dot, Y_dot, phi, phi_dot]
    theta1 = (X, Y),  theta2 = v_c (cos psi, sin psi),  alpha = (phi, phi_dot)

Plant ((63)-(65), ``steer`` the steering angle the front fork actually has)::

    X_dot = v_c cos psi,  Y_dot = v_c sin psi,  v_c_dot = u_f,
    psi_dot = v_c cos(caster) tan(steer) / (l cos phi)                                         (64)
    J_t phi_ddot = -m_b h_b v_c^2 / l cos(caster) tan(steer) + m_b h_b g sin phi              (65)
    J_t = m_b h_b^2 + J_b

Sign convention: positive steer turns left (psi_dot > 0) and its centrifugal term pushes the roll negative, so
positive phi is a lean to the left, into a counter-clockwise turn; gravity makes ``phi = 0`` unstable.

There are no published numbers for the Rutgers bikebot; the defaults are DESIGN.md's stand-in, the riderless
robotised e-bike "Balanceassist v1" of the public BicycleParameters data set. In the model, mass only enters
through ``J_t / (m_b h_b) = h_b + J_b / (m_b h_b)`` (an effective pendulum length, 0.66 m by default): a mass
error matters only through the ``J_b / (m_b h_b)`` part of it.

Plant-only deviations (neutral in the vendor model): ``steer_offset``, a zero-point error of the steering
actuator (the fork sits at ``u_d + steer_offset``), plus the engine-side actuation delay ``delay_s``.

Speeds near zero: the bikebot's roll authority scales with ``v_c^2``, so inverting for the steering divides by
``v_c^2``; the model floors the speed at ``params.v_min`` there (the resulting steering is clipped by the
actuator limits anyway). ``from_x`` maps ``theta2`` to ``v_c = |theta2| >= 0``, so the coordinate round trip
holds for forward motion (``v_c >= 0``) with ``psi`` wrapped to ``(-pi, pi]``.

EIC gains (:data:`EIC_GAINS`): the steering authority is small. At 2 m/s, ``|steer| <= 0.6`` rad can hold at
most ~14 deg of roll (``g sin phi = v^2 cos(caster) tan(0.6) / l``), and the roll loop has a
non-minimum-phase zero at ``sqrt(m_b h_b g / J_t)`` ~ 3.9 rad/s (to lean left the bike must first steer
right). The Furuta's high-gain ``eps = 0.1`` (inner poles near 22 rad/s) saturates the steering on a degree of
roll error, and the bike falls within 2 s. ``k0 = 0.5, k1 = 1`` puts the outer poles at ``-0.5 +- 0.5j``, well
below that zero. ``k_p = 4, k_d = 6, eps = 0.25`` puts the inner poles at -3 and -21 rad/s and satisfies
``k_d^2 > 4 k_p`` (Lemma 2). A batched grid over ``k0, k1, eps, (k_p, k_d)`` chose them: no falls on the line,
sinusoid and circle, nominal and ``vendor_gap`` with two-step delay, from 0.3 m / 5 deg / 3 deg off the
reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from gpbal.batched import small_matmul
from gpbal.robots.base import DynamicsModel, EICGains, InputFrame, Robot
from gpbal.robots.bikebot_params import BIKEBOT, BIKEBOT_MISMATCH, BikebotParams  # noqa: F401 (re-exported)

G = 9.81


#: The twin's parameters: ``name: (low, high, source)``, the physical range the calibration searches.
BIKEBOT_TWIN_RANGES: dict[str, tuple[float, float, str]] = {
    "h_b": (0.532, 0.532 * 1.3, "the computer, batteries and actuators sit high on the frame: COM up to +30 %"),
    "steer_offset": (0.0, 0.02, "steering encoder zero-point error from mounting: up to ~1 deg"),
    "lag_s": (0.0, 0.08, "steering servo bandwidth 2-10 Hz (time constant 16-80 ms) under the fork's load"),
    "delay_s": (0.0, 0.04, "servo bus + amplifier latency: up to two 20 ms periods"),
    "backlash": (0.0, 0.017, "steering play at the fork: servo gearhead (0.3-1 deg for planetary heads) plus the "
                             "linkage; a position servo's stiction dead band adds to it: up to 1 deg"),
    "ud_dist_std": (0.0, 0.02, "steering disturbance from ground contact and trail torque on a position-"
                               "controlled fork: up to ~1 deg"),
    "uf_dist_std": (0.0, 0.5, "speed-loop error of the drive (hub motor under a speed controller): up to "
                              "0.5 m/s^2 of acceleration error"),
    "alpha_dist_std": (0.0, 1.0, "wind / ground slope on the roll: a 10 N side gust at the COM is ~0.5 rad/s^2 "
                                 "on J_t = 11.6 kg m^2"),
    "alpha_bias_std": (0.0, 0.035, "IMU roll bias (mounting, attitude-filter drift): up to 2 deg"),
    "alpha_noise_std": (0.0, 0.005, "IMU roll noise after its attitude filter: up to 0.3 deg"),
}


#: EIC baseline gains for this bikebot (module docstring: why these).
EIC_GAINS = EICGains(k0=0.5, k1=1.0, k_p=4.0, k_d=6.0, eps=0.25)


class BikebotModel(DynamicsModel):
    """Bikebot dynamics (63)-(65) for one parameter set; batched over ``B``."""

    m = 2
    n = 1

    def __init__(self, params: BikebotParams) -> None:
        self.p = params

    # -- the two physical relations (64), (65), shared by every method ----------------------------------
    def _steer(self, u_d: Tensor) -> Tensor:
        """Fork angle the plant realises from the command ``u_d`` (``B``)."""
        return u_d + self.p.steer_offset

    def _yaw_rate(self, v: Tensor, roll: Tensor, steer: Tensor) -> Tensor:
        """(64): ``psi_dot`` (``B``) from speed, roll and fork angle (each ``B``)."""
        p = self.p
        return v * math.cos(p.caster) * torch.tan(steer) / (p.l * torch.cos(roll))

    def _roll_acc(self, v: Tensor, roll: Tensor, steer: Tensor) -> Tensor:
        """(65): ``phi_ddot`` (``B``) from speed, roll and fork angle (each ``B``)."""
        p = self.p
        mh = p.m_b * p.h_b
        return (-mh * v**2 / p.l * math.cos(p.caster) * torch.tan(steer) + mh * G * torch.sin(roll)) / p.J_t

    @staticmethod
    def heading(x: Tensor) -> tuple[Tensor, Tensor]:
        """Yaw ``psi = atan2(Y_dot, X_dot)`` and speed ``v_c = |theta2|`` (each ``B``) of ``x`` (``B x 6``).

        At standstill ``atan2(0, 0) = 0``: the heading is then arbitrary, and +X is as good as any.
        """
        return torch.atan2(x[:, 3], x[:, 2]), torch.hypot(x[:, 2], x[:, 3])

    # -- DynamicsModel ------------------------------------------------------------------------------------
    def dynamics(self, s: Tensor, u: Tensor) -> Tensor:
        """(63)-(65) on the internal state.

        Args:
            s: ``B x 6`` ``[X, Y, psi, v_c, phi, phi_dot]``.
            u: ``B x 2`` ``[steer command, v_c_dot]``.

        Returns:
            ``B x 6`` time derivative.
        """
        psi, v, roll, roll_d = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
        steer = self._steer(u[:, 0])
        return torch.stack(
            [
                v * torch.cos(psi),
                v * torch.sin(psi),
                self._yaw_rate(v, roll, steer),
                u[:, 1],
                roll_d,
                self._roll_acc(v, roll, steer),
            ],
            dim=1,
        )

    def f_theta(self, x: Tensor, u: Tensor) -> Tensor:
        """``f_theta``: ``[X_ddot, Y_ddot]`` (``B x 2``) from ``x`` (``B x 6``), ``u`` (``B x 2``).

        ``theta2_dot = u_f (cos psi, sin psi) + v_c psi_dot (-sin psi, cos psi)``, (63) with (64).
        """
        psi, v = self.heading(x)
        c, s = torch.cos(psi), torch.sin(psi)
        a_n = v * self._yaw_rate(v, x[:, 4], self._steer(u[:, 0]))
        return torch.stack([u[:, 1] * c - a_n * s, u[:, 1] * s + a_n * c], dim=1)

    def f_alpha(self, x: Tensor, u: Tensor) -> Tensor:
        """(65): ``phi_ddot`` (``B x 1``) from ``x`` (``B x 6``), ``u`` (``B x 2``); ``u_f`` is unused."""
        _, v = self.heading(x)
        return self._roll_acc(v, x[:, 4], self._steer(u[:, 0])).unsqueeze(1)

    def inverse_alpha(self, x: Tensor, v: Tensor, u_f: Tensor) -> Tensor:
        """Steering command that gives ``phi_ddot = v``: (65) solved for ``tan(steer)``.

        ``tan(steer) = l (m_b h_b g sin phi - J_t v) / (m_b h_b v_c^2 cos(caster))``, the argument of Appendix
        II.B's ``kappa_alpha``. ``v_c`` is floored at ``v_min``; ``atan`` keeps the fork in ``(-pi/2, pi/2)``.

        Args:
            x: ``B x 6`` paper coordinates.
            v: ``B x 1`` desired ``phi_ddot``.
            u_f: ``B x 1`` speed rate (unused: it does not enter (65)).

        Returns:
            ``B x 1`` steering command ``u_d`` (unclipped).
        """
        p = self.p
        _, speed = self.heading(x)
        speed = speed.clamp_min(p.v_min)
        mh = p.m_b * p.h_b
        num = p.l * (mh * G * torch.sin(x[:, 4]) - p.J_t * v[:, 0])
        tan_steer = num / (mh * speed**2 * math.cos(p.caster))
        return (torch.atan(tan_steer) - p.steer_offset).unsqueeze(1)

    def bem(self, x: Tensor, z_f: Tensor) -> tuple[Tensor, Tensor]:
        """Balance roll and speed rate that realise the external acceleration ``z_f``.

        Split ``z_f`` along the current heading ``psi = atan2(Y_dot, X_dot)``: tangential
        ``a_t = z_f . (cos psi, sin psi)`` and normal ``a_n = z_f . (-sin psi, cos psi)``. By (63) the
        tangential part is the speed rate, ``u_f = a_t``, and the normal part is ``v_c psi_dot``, so
        ``psi_dot = a_n / v_c``. (64) then asks for ``tan(steer) = a_n l cos phi / (v_c^2 cos(caster))``.
        Putting that steering into (65) with ``phi_ddot = 0``::

            0 = -m_b h_b (v_c^2 / l) cos(caster) * a_n l cos phi / (v_c^2 cos(caster)) + m_b h_b g sin phi
              = m_b h_b (g sin phi - a_n cos phi)     =>     tan phi_e = a_n / g.

        ``v_c``, ``l``, ``caster``, ``m_b``, ``h_b`` and ``J_t`` all cancel, so the manifold is parameter-free
        and needs no division by the speed (the ``1 / v_c`` of ``psi_dot`` cancels the ``v_c^2`` of (65)).

        Args:
            x: ``B x 6`` paper coordinates (only ``theta2`` is used, for the heading).
            z_f: ``B x 2`` desired ``[X_ddot, Y_ddot]``.

        Returns:
            ``phi_e`` (``B x 1``) and ``u_f = a_t`` (``B x 1``, unclipped).
        """
        psi, _ = self.heading(x)
        c, s = torch.cos(psi), torch.sin(psi)
        a_t = c * z_f[:, 0] + s * z_f[:, 1]
        a_n = -s * z_f[:, 0] + c * z_f[:, 1]
        return torch.atan(a_n / G).unsqueeze(1), a_t.unsqueeze(1)


class Bikebot(Robot):
    """The bikebot: plant with mismatch, vendor model, steering and drive limits, fall at 60 deg roll."""

    name, m, n = BIKEBOT.name, BIKEBOT.m, BIKEBOT.n
    theta_metric = ("rmse_position_m", 1.0)
    alpha_metric = ("rmse_roll_deg", 180.0 / math.pi)
    eic_gains = EIC_GAINS
    #: learned in the heading frame, where the circle's headings are not an extrapolation (docs/design.md)
    gp_frame = "heading"
    x0_std = (0.1, 0.1, 0.05, 0.05, 0.02, 0.02)  # X, Y, X_dot, Y_dot, phi, phi_dot
    gp_inputs = ("X_dot", "Y_dot", "phi", "phi_dot", "phi_ddot", "v_dot")  # invariant to (X, Y)
    twin_ranges = BIKEBOT_TWIN_RANGES
    alpha_rate_index = (5,)  # internal state [X, Y, psi, v_c, phi, phi_dot]
    position_input = BIKEBOT.position_input  # u_d is the steering servo's angle command

    def __init__(self, mismatch: str = "none", params: dict | None = None) -> None:
        nominal, plant, self.delay_s, self.rig = BIKEBOT.parameters(mismatch, params)
        self.mismatch = mismatch
        self.params = nominal
        self.nominal = BikebotModel(nominal)
        self.plant = BikebotModel(plant)
        self.spec = BIKEBOT.spec
        self.u_low = torch.tensor([-nominal.steer_max, -nominal.accel_max], dtype=torch.float64)
        self.u_high = torch.tensor([nominal.steer_max, nominal.accel_max], dtype=torch.float64)
        self.fall_angle = math.radians(60.0)
        # Position in metres, roll in radians; exact unless a sensor model is configured.
        # Measurement resolution of (X, Y, phi): 0.1 mm positions (odometry fused with RTK) and 0.2 mrad roll (IMU);
        # used by the quantised sensor and in data collection, so the numerically differentiated labels
        # carry realistic noise instead of being exact.
        self.angle_resolution = torch.tensor([1e-4, 1e-4, 2e-4], dtype=torch.float64)

    def to_x(self, s: Tensor) -> Tensor:
        """Internal ``[X, Y, psi, v_c, phi, phi_dot]`` -> ``[X, Y, X_dot, Y_dot, phi, phi_dot]`` (B x 6)."""
        psi, v = s[:, 2], s[:, 3]
        vx, vy = v * torch.cos(psi), v * torch.sin(psi)
        return torch.stack([s[:, 0], s[:, 1], vx, vy, s[:, 4], s[:, 5]], dim=1)

    def from_x(self, x: Tensor) -> Tensor:
        """``[X, Y, X_dot, Y_dot, phi, phi_dot]`` -> internal ``[X, Y, psi, v_c, phi, phi_dot]``, ``B x 6``.

        ``v_c = |theta2| >= 0`` and ``psi = atan2(Y_dot, X_dot)`` in ``(-pi, pi]``.
        """
        psi, v = BikebotModel.heading(x)
        return torch.stack([x[:, 0], x[:, 1], psi, v, x[:, 4], x[:, 5]], dim=1)

    def error_frame(self, theta_d: Tensor) -> Tensor:
        """Rotation by ``-psi_d`` (``psi_d`` the reference heading) of position and velocity errors, ``B x 4 x 4``."""
        v = theta_d[:, 2:4]
        speed = v.norm(dim=1).clamp_min(1e-9)
        c, s = v[:, 0] / speed, v[:, 1] / speed
        rot = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2)  # R(-psi)
        out = theta_d.new_zeros(theta_d.shape[0], 4, 4)
        out[:, :2, :2] = rot
        out[:, 2:, 2:] = rot
        return out

    def input_frame(self, name: str) -> InputFrame | None:
        """``"heading"``: the GPs learn in the frame rotated by the heading (:class:`HeadingFrame`)."""
        if name == "heading":
            return HeadingFrame()
        return super().input_frame(name)


#: ``[a, b] @ _QUARTER_TURN = [b, -a]``, and ``(c, s) @ _QUARTER_TURN^T = (-s, c)``
_QUARTER_TURN = torch.tensor([[0.0, -1.0], [1.0, 0.0]], dtype=torch.float64)
#: ``(cos psi, sin psi) @ _ROTATION_ENTRIES`` = the entries ``[c, -s, s, c]`` of ``R(psi)``, row by row
_ROTATION_ENTRIES = torch.tensor([[1.0, 0.0, 0.0, 1.0], [0.0, -1.0, 1.0, 0.0]], dtype=torch.float64)


class HeadingFrame(InputFrame):
    """The bikebot's rotation symmetry about the vertical (DESIGN.md §4).

    The dynamics (63)-(65) are invariant to rotating the plane: in the frame rotated by ``-psi``,
    ``psi = atan2(Y_dot, X_dot)``, the velocity is ``(v, 0)`` and the acceleration is ``(a_t, a_n)``, whatever the
    heading. GPs learned there need not extrapolate in ``psi`` when the test path (the circle) visits headings
    the training sinusoids (headings within a cone around 0) never did. This uses a symmetry, not a physical
    model: nothing of (63)-(65) enters the GP.

    Columns of ``z``: ``[X, Y, X_dot, Y_dot, phi, phi_dot, phi_ddot, v_dot]``.
    """

    # Planar vectors are rotated as rows: for a row q (``... x 2``), ``q @ R(psi)`` is ``R(-psi) q`` and
    # ``q @ R(psi)^T`` is ``R(psi) q``, so position and velocity rotate together in one product of a ``2 x 2``
    # block. The MPC calls these at every horizon step of every rollout, where each small tensor operation costs
    # about as much as the arithmetic, so they are written with as few operations as the formulas allow.
    @staticmethod
    def _heading(z: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``R(psi)`` (``... x 2 x 2``), the unit heading ``(cos psi, sin psi)`` (``... x 2``) and the speed ``v``
        (``... x 1``) of the velocity columns of ``z``."""
        vel = z[..., 2:4]
        v = torch.linalg.vector_norm(vel, dim=-1, keepdim=True).clamp_min(1e-9)
        cs = vel / v
        return (cs @ _ROTATION_ENTRIES.to(cs.dtype)).unflatten(-1, (2, 2)), cs, v

    @staticmethod
    def _d_psi(cs: Tensor, v: Tensor) -> Tensor:
        """``d psi / d(X_dot, Y_dot) = (-s, c) / v`` (``... x 2``) from the unit heading ``cs`` and speed ``v``."""
        return (cs @ _QUARTER_TURN.to(cs.dtype).mT) / v

    @staticmethod
    def _to_frame(z: Tensor, rot: Tensor) -> Tensor:
        return torch.cat([(z[..., :4].unflatten(-1, (2, 2)) @ rot).flatten(-2), z[..., 4:]], dim=-1)

    def to_frame(self, z: Tensor) -> Tensor:
        """``... x 8`` world inputs -> the same columns with positions and velocity rotated by ``-psi``."""
        return self._to_frame(z, self._heading(z)[0])

    def theta_to_frame(self, z: Tensor, y_theta: Tensor) -> Tensor:
        """World ``(X_ddot, Y_ddot)`` (``... x 2``) -> ``(a_t, a_n)``."""
        return (y_theta.unsqueeze(-2) @ self._heading(z)[0]).squeeze(-2)

    def theta_from_frame(self, z: Tensor, mean: Tensor, var: Tensor) -> tuple[Tensor, Tensor]:
        """Frame mean ``... x 2`` and variances ``... x 2`` -> world mean and covariance ``... x 2 x 2``."""
        rot = self._heading(z)[0]
        return (mean.unsqueeze(-2) @ rot.mT).squeeze(-2), (rot * var.unsqueeze(-2)) @ rot.mT

    def inputs(self, z: Tensor, columns: Sequence[int]) -> Tensor:
        # the frame's velocity is (|v|, 0) whatever the heading: GPs that leave the positions out (as configured)
        # need no rotation, only the speed (4 operations against ~18 for to_frame and an index)
        d = z.shape[-1]
        if tuple(columns) == (2, *range(4, d)):
            return torch.cat([torch.linalg.vector_norm(z[..., 2:4], dim=-1, keepdim=True), z[..., 4:]], dim=-1)
        return super().inputs(z, columns)

    def theta_mean(self, z: Tensor, frame_mean: Callable[[Tensor], Tensor], columns: Sequence[int]) -> Tensor:
        rot = self._heading(z)[0]
        return (rot @ frame_mean(self.inputs(z, columns)).unsqueeze(-1)).squeeze(-1)

    # Closed-form Jacobians (the Gauss-Newton MPC calls them at every horizon step). With psi = atan2(Y_dot, X_dot),
    # d psi / d(X_dot, Y_dot) = (-s, c) / v, and for any rotated vector q' = R(-psi) q, d q' / d psi = (q'_1, -q'_0);
    # for the world output a_w = R(psi) a_f, d a_w / d psi = (-a_w1, a_w0). Only the velocity columns move psi.
    def to_frame_jacobian(self, z: Tensor, h: float = 1e-5) -> tuple[Tensor, Tensor]:
        rot, cs, v = self._heading(z)
        q = z[..., :4].unflatten(-1, (2, 2)) @ rot  # rotated position and velocity, as rows
        zf = torch.cat([q.flatten(-2), z[..., 4:]], dim=-1)
        d = z.shape[-1]
        jac = z.new_zeros(*z.shape, d)
        jac.diagonal(dim1=-2, dim2=-1)[..., 4:] = 1.0
        jac[..., 0:2, 0:2] = rot.mT  # R(-psi)
        jac[..., 2:4, 2:4] = rot.mT
        turn = (q @ _QUARTER_TURN.to(q.dtype)).flatten(-2)  # d zf[0:4] / d psi: (q'_1, -q'_0) per vector
        jac[..., 0:4, 2:4] += turn.unsqueeze(-1) * self._d_psi(cs, v).unsqueeze(-2)
        return zf, jac

    def theta_from_frame_jacobian(self, z: Tensor, mean: Tensor, h: float = 1e-5) -> tuple[Tensor, Tensor, Tensor]:
        rot, cs, v = self._heading(z)
        world = (mean.unsqueeze(-2) @ rot.mT).squeeze(-2)
        turn = torch.stack([-world[..., 1], world[..., 0]], -1)
        w_z = z.new_zeros(*world.shape, z.shape[-1])
        w_z[..., 2:4] = turn.unsqueeze(-1) * self._d_psi(cs, v).unsqueeze(-2)
        return world, rot, w_z

    def pull_back(self, z: Tensor, jac_f: Tensor, mean_f: Tensor | None = None, h: float = 1e-5,
                  columns: Sequence[int] | None = None) -> tuple[Tensor | None, Tensor]:
        # Without the dense d x d frame Jacobian. The frame's velocity is (v, 0) whatever the heading, so
        # d zf[2:4] / d(X_dot, Y_dot) = [[c, s], [0, 0]]: the velocity columns are jac_f's v column times (c, s).
        # A rotated position turns with psi (d zf[0:2] / d psi = (q'_1, -q'_0)), and a world output R(psi) y_f
        # rotates jac_f's rows and turns with psi too. A query of GPs that leave the positions out (translation
        # invariant, as configured) is ~12 operations for kappa_alpha and ~25 for theta2_dot, against ~40 and
        # ~75 through the two Jacobians.
        rot, cs, v = self._heading(z)
        world = None
        if mean_f is not None:
            world = (mean_f.unsqueeze(-2) @ rot.mT).squeeze(-2)
            jac_f = small_matmul(rot, jac_f)  # (R G) T = R (G T): rows to the world first
        vel = jac_f[..., 2:3] * cs.unsqueeze(-2)  # ... x p x 2
        turn_out = None if world is None else torch.stack([-world[..., 1], world[..., 0]], -1).unsqueeze(-1)
        if columns is None or 0 in columns or 1 in columns:
            q = z[..., :2].unsqueeze(-2) @ rot  # the rotated position, as a row
            turn = (q @ _QUARTER_TURN.to(q.dtype)).mT  # ... x 2 x 1: d zf[0:2] / d psi
            pos = small_matmul(jac_f[..., :2], rot.mT)
            along = small_matmul(jac_f[..., :2], turn)  # ... x p x 1
            turn_out = along if turn_out is None else turn_out + along
        else:
            pos = jac_f.new_zeros(*jac_f.shape[:-1], 2)
        if turn_out is not None:
            vel = vel + turn_out * self._d_psi(cs, v).unsqueeze(-2)
        return world, torch.cat([pos, vel, jac_f[..., 4:]], dim=-1)
