"""The robot interface every controller, the engine and data collection talk to.

A robot bundles

- a *plant*: the simulated truth, continuous dynamics ``ds/dt = plant.dynamics(s, u)`` on the robot's own
  internal state ``s`` (``B x S``);
- a *nominal model* with the same interface and vendor parameters, used by the EIC baseline (and by the
  "oracle" controllers, which are handed the plant's model instead);
- the map from the internal state to the paper's coordinates ``x = [theta1 (m), theta2 (m), alpha1 (n),
  alpha2 (n)]`` (``B x (2m+2n)``) and back, input bounds, the fall test, and sensor resolution.

Controllers only ever see ``x`` (measured) and produce ``u = [u_d (n), u_f (m-n)]``; nothing outside
``gpbal/robots`` knows which robot it drives.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from gpbal.batched import small_matmul
from gpbal.robots.definition import StateSpec, frame_error, scaled_plant
from gpbal.sim.rig_effects import RigEffects


class DynamicsModel(abc.ABC):
    """Analytic model of a balance robot in EIC form (paper (3), (14)).

    Subclasses hold one parameter set. The same class serves as plant (true parameters plus mismatch) and as
    nominal model (vendor parameters). All methods are batched over the leading dimension.
    """

    m: int
    n: int

    @abc.abstractmethod
    def dynamics(self, s: Tensor, u: Tensor) -> Tensor:
        """Continuous dynamics of the internal state.

        Args:
            s: ``B x S`` internal state.
            u: ``B x m`` input ``[u_d, u_f]``.

        Returns:
            ``B x S`` time derivative.
        """

    @abc.abstractmethod
    def f_theta(self, x: Tensor, u: Tensor) -> Tensor:
        """External-subsystem acceleration ``theta2_dot = f_theta(theta, alpha, u)`` (``B x m``)."""

    @abc.abstractmethod
    def f_alpha(self, x: Tensor, u: Tensor) -> Tensor:
        """Internal-subsystem acceleration ``alpha2_dot = f_alpha(theta, alpha, u)`` (``B x n``)."""

    @abc.abstractmethod
    def inverse_alpha(self, x: Tensor, v: Tensor, u_f: Tensor) -> Tensor:
        """Inverse dynamics (8): ``u_d`` such that ``f_alpha(x, [u_d, u_f]) = v``.

        Args:
            x: ``B x (2m+2n)`` state in paper coordinates.
            v: ``B x n`` desired ``alpha2_dot``.
            u_f: ``B x (m-n)`` the remaining inputs.

        Returns:
            ``B x n`` ``u_d`` (unclipped).
        """

    def kappa_alpha(self, x: Tensor, alpha2_dot: Tensor, u_f: Tensor) -> Tensor:
        """The function gp_alpha learns (15): ``kappa_alpha = f_alpha^{-1}(theta, alpha, a2dot, u_f) - a2dot``.

        Returns ``B x n``.
        """
        return self.inverse_alpha(x, alpha2_dot, u_f) - alpha2_dot

    @abc.abstractmethod
    def bem(self, x: Tensor, z_f: Tensor) -> tuple[Tensor, Tensor]:
        """Balance equilibrium manifold (6) under the external tracking law ``z_f``.

        Args:
            x: ``B x (2m+2n)`` current state (theta part used; alpha as initial guess where iterative).
            z_f: ``B x m`` desired external acceleration.

        Returns:
            ``alpha1_e`` (``B x n``) and the remaining inputs ``u_f`` (``B x (m-n)``) that realise ``z_f`` at the
            equilibrium.
        """


def perturbed(z: Tensor, k: int, h: float) -> Tensor:
    """``2k x ... x d``: ``z + h e_i`` for the first ``k`` columns, then ``z - h e_i``."""
    step = h * torch.eye(k, z.shape[-1], dtype=z.dtype, device=z.device).reshape(k, *([1] * (z.dim() - 1)), -1)
    return torch.cat([z + step, z - step])


def central_difference(values: Tensor, k: int, h: float) -> Tensor:
    """``... x p x k`` derivatives from ``2k x ... x p`` values at :func:`perturbed` points."""
    return ((values[:k] - values[k:]) / (2 * h)).movedim(0, -1)


class InputFrame(abc.ABC):
    """A symmetry of the dynamics the GPs can be learned in (e.g. the bikebot's heading frame)."""

    @abc.abstractmethod
    def to_frame(self, z: Tensor) -> Tensor:
        """``... x d_z`` inputs -> the same columns expressed in the frame."""

    @abc.abstractmethod
    def theta_from_frame(self, z: Tensor, mean: Tensor, var: Tensor) -> tuple[Tensor, Tensor]:
        """Frame outputs (``... x m`` mean, ``... x m`` variance) -> world mean ``... x m`` and covariance
        ``... x m x m``."""

    def inputs(self, z: Tensor, columns: Sequence[int]) -> Tensor:
        """``to_frame(z)[..., columns]`` (``... x len(columns)``): the inputs of a GP learned in the frame. A frame
        may build only the columns asked for (the MPC queries its GPs hundreds of times per control step)."""
        return self.to_frame(z)[..., list(columns)]

    def theta_mean(self, z: Tensor, frame_mean: Callable[[Tensor], Tensor], columns: Sequence[int]) -> Tensor:
        """World ``theta2_dot`` mean (``... x m``) at ``z`` (``... x d``) of ``frame_mean``, a model learned in the
        frame on its inputs ``columns``: ``frame_mean(inputs(z, columns))`` mapped back, without the covariance
        (the MPC's mean-only rollouts call it at every horizon step; a frame overrides it to compute what both maps
        share once)."""
        mean = frame_mean(self.inputs(z, columns))
        return self.theta_from_frame(z, mean, torch.zeros_like(mean))[0]

    @abc.abstractmethod
    def theta_to_frame(self, z: Tensor, y_theta: Tensor) -> Tensor:
        """World targets ``... x m`` -> frame targets (used to build the training set)."""

    def to_frame_jacobian(self, z: Tensor, h: float = 1e-5) -> tuple[Tensor, Tensor]:
        """``to_frame(z)`` (``... x d``) and its Jacobian ``d to_frame / d z`` (``... x d x d``).

        The Gauss-Newton MPC chains the GPs' closed-form Jacobians through the frame at every horizon step.
        Default: central differences of :meth:`to_frame` (``O(h^2)``), all ``2d`` points in one stacked batch;
        a frame with a closed form overrides it (it is called hundreds of times per control step).
        """
        d = z.shape[-1]
        values = self.to_frame(torch.cat([z[None], perturbed(z, d, h)]))
        return values[0], central_difference(values[1:], d, h)

    def theta_from_frame_jacobian(self, z: Tensor, mean: Tensor, h: float = 1e-5) -> tuple[Tensor, Tensor, Tensor]:
        """The world mean of frame mean ``mean`` (``... x m``) at ``z`` and its two Jacobians: ``d world / d mean``
        (``... x m x m``) and ``d world / d z`` at fixed ``mean`` (``... x m x d``).

        Default: central differences of :meth:`theta_from_frame` in both arguments (``O(h^2)``), stacked.
        """
        d, m = z.shape[-1], mean.shape[-1]
        zs = torch.cat([z[None], perturbed(z, d, h), z.expand(2 * m, *z.shape)])
        ms = torch.cat([mean[None], mean.expand(2 * d, *mean.shape), perturbed(mean, m, h)])
        world = self.theta_from_frame(zs, ms, torch.zeros_like(ms))[0]
        return world[0], central_difference(world[2 * d + 1 :], m, h), central_difference(world[1 : 2 * d + 1], d, h)

    def pull_back(self, z: Tensor, jac_f: Tensor, mean_f: Tensor | None = None, h: float = 1e-5,
                  columns: Sequence[int] | None = None) -> tuple[Tensor | None, Tensor]:
        """The Jacobian in the world inputs ``z`` (``... x d``) of a model learned in the frame, from its Jacobian
        ``jac_f`` in the frame's inputs (``... x p x d``, ``d y_f / d to_frame(z)``).

        ``mean_f``: ``None`` for an output the frame leaves alone (kappa_alpha): returns ``(None, jac_f T)``
        with ``T = d to_frame / d z``. Given (the frame's theta2_dot mean, ``... x m``): the output is mapped
        back to the world, and this returns its world mean and ``d world / d z`` (``... x m x d``).
        ``columns``: the frame inputs ``jac_f`` can be non-zero in (the model's inputs; ``None``: any), which a
        frame may use to skip the others' terms.

        Default: the chain rule through :meth:`to_frame_jacobian` and :meth:`theta_from_frame_jacobian`; a
        frame whose Jacobians have structure (rotations) overrides it with fewer operations (the Gauss-Newton
        MPC calls it at every model query of its rollouts).
        """
        jac = small_matmul(jac_f, self.to_frame_jacobian(z, h)[1])
        if mean_f is None:
            return None, jac
        world, w_m, w_z = self.theta_from_frame_jacobian(z, mean_f, h)
        return world, small_matmul(w_m, jac) + w_z


@dataclass
class EICGains:
    """Gains of the EIC baseline (Getz, paper Section II-B); the defaults are the paper's Furuta gains.

    Attributes:
        k0, k1: external tracking gains on ``e_theta1``, ``e_theta2`` (``z_f = theta_1d_ddot - k1 e_2 - k0 e_1``).
        k_p, k_d, eps: internal high-gain PD, ``v = w - (k_d/eps) e_alpha2 - (k_p/eps^2) e_alpha1``.
    """

    k0: float = 4.0
    k1: float = 4.0
    k_p: float = 5.0
    k_d: float = 5.0
    eps: float = 0.1

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"controller.{f.name} must be a finite number > 0, got {value!r}")


class Robot(abc.ABC):
    """A simulated balance robot: plant, nominal model, coordinate maps, bounds and fall test.

    Attributes:
        name: registry name (``furuta``, ``bikebot``, ...).
        m, n: actuated and unactuated degrees of freedom (m >= n).
        plant: the truth the engine integrates (may differ from ``nominal`` by the mismatch preset).
        nominal: vendor-parameter model for the EIC baseline.
        spec: column names.
        u_low, u_high: ``m`` input bounds, enforced by the engine (actuator saturation).
        fall_angle: a run fails when any ``|alpha1|`` exceeds this (rad).
        angle_resolution: encoder resolution of the measured positions ``[theta1, alpha1]`` (rad or m per count,
            ``m + n``), used by the quantised sensor; 0 means exact.
        delay_s: actuation delay in seconds (part of the mismatch preset); the engine rounds it to control periods.
        rig: the rig effects the engine applies (deadzone, actuator lag, disturbances, measurement bias and noise;
            :mod:`gpbal.sim.rig`), part of the mismatch preset; all off by default.
        position_input: ``u_d`` commands a position (the bikebot's steering angle), not a torque or voltage: the
            rig's backlash is then a play on it (:mod:`gpbal.sim.rig`).
        alpha_rate_index: the ``n`` columns of ``alpha2`` in the plant's internal state ``s`` (where the rig's
            internal-subsystem disturbance acts); default: ``s`` is ``x``.
        theta_metric, alpha_metric: ``(name, scale)`` of the reported RMSE of ``||e_theta1||`` and ``||e_alpha1||``
            (the scale converts SI to the reported unit, e.g. degrees).
        eic_gains: the EIC baseline's gains for this robot (an :class:`EICController` without gains uses them).
        gp_frame: the symmetry frame its GPs are learned in by default (:meth:`input_frame`; ``"none"``: world).
        x0_std: ``2m+2n`` std of the initial-condition perturbation about the reference at t = 0
            (:func:`~gpbal.sim.initial.initial_states`).
        gp_inputs: the ``z`` columns its GPs use by default; the paper feeds all of theta, these drop what the
            physics ignores (empty: every column).
    """

    name: str
    m: int
    n: int
    plant: DynamicsModel
    nominal: DynamicsModel
    spec: StateSpec
    u_low: Tensor
    u_high: Tensor
    fall_angle: float
    angle_resolution: Tensor
    delay_s: float = 0.0
    rig: RigEffects = RigEffects()
    position_input: bool = False
    theta_metric: tuple[str, float] = ("rmse_theta", 1.0)
    alpha_metric: tuple[str, float] = ("rmse_alpha_deg", 180.0 / math.pi)
    eic_gains: EICGains = EICGains()
    gp_frame: str = "none"
    x0_std: tuple[float, ...] = ()
    gp_inputs: tuple[str, ...] = ()
    #: the twin preset's (``paper_rig``) parameters: ``name: (low, high, source)``, their physical ranges
    twin_ranges: dict = {}

    @property
    def x_dim(self) -> int:
        return 2 * self.m + 2 * self.n

    @property
    def alpha_rate_index(self) -> tuple[int, ...]:
        return tuple(range(2 * self.m + self.n, 2 * self.m + 2 * self.n))

    @abc.abstractmethod
    def to_x(self, s: Tensor) -> Tensor:
        """Internal plant state ``B x S`` -> paper coordinates ``B x (2m+2n)``."""

    @abc.abstractmethod
    def from_x(self, x: Tensor) -> Tensor:
        """Paper coordinates ``B x (2m+2n)`` -> internal plant state ``B x S`` (for initial conditions)."""

    def input_frame(self, name: str) -> InputFrame | None:
        """The symmetry frame ``name`` the GPs may be learned in (``"none"``: world coordinates, ``None``).

        Robots with a symmetry (the bikebot's heading) override this.
        """
        if name == "none":
            return None
        raise ValueError(frame_error(name, self.name))

    def error_frame(self, theta_d: Tensor) -> Tensor | None:
        """Rotation (``B x 2m x 2m``) taking tracking errors into the reference's own frame, or ``None``.

        The MPC's terminal weight is linearised once, at the reference's start; a robot whose dynamics are
        invariant to a rotation (the bikebot's heading) returns the rotation that expresses the terminal error
        in the frame the weight was computed in. ``theta_d``: ``B x 2m`` reference ``[theta_1d, theta_2d]``.
        """
        return None

    def clip_input(self, u: Tensor) -> Tensor:
        """Actuator saturation; ``B x m`` -> ``B x m``."""
        return torch.maximum(torch.minimum(u, self.u_high.to(u)), self.u_low.to(u))

    def failed(self, x: Tensor, fall_angle: float | None = None) -> Tensor:
        """``B`` bool: the robot has fallen (``|alpha1| > fall_angle``) or the state is not finite."""
        limit = self.fall_angle if fall_angle is None else fall_angle
        alpha1 = x[:, 2 * self.m : 2 * self.m + self.n]
        return (alpha1.abs() > limit).any(dim=1) | ~torch.isfinite(x).all(dim=1)

    def scale_gap(self, gap: float = 1.0, plant: dict | None = None) -> None:
        """Rebuild the plant as ``nominal + gap * (preset plant - nominal)`` for every parameter the mismatch
        preset changes, then apply the plant-only overrides ``plant`` (parameter names, ``delay_s`` and the rig
        effects of :class:`~gpbal.sim.rig.RigEffects`, e.g. ``tau_c``, ``deadzone``, ``alpha_dist_std``).

        ``gap = 1`` gives the preset's plant, ``gap = 0`` the nominal model. The mismatch label becomes
        ``"<preset> g=<gap>"`` plus the overrides, so results of a gap sweep group per plant. The preset's
        actuation delay and rig effects are kept (axes of their own, set via ``plant``).
        """
        params, self.delay_s, self.rig, label = scaled_plant(self.nominal.p, self.plant.p, self.delay_s, self.rig,
                                                             gap, plant, self.name)
        self.plant = type(self.plant)(params)
        self.mismatch = f"{getattr(self, 'mismatch', 'none')}{label}"

    def split(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``x`` (``... x (2m+2n)``) -> ``theta1, theta2, alpha1, alpha2``."""
        m, n = self.m, self.n
        return x[..., :m], x[..., m : 2 * m], x[..., 2 * m : 2 * m + n], x[..., 2 * m + n :]
