"""The solvers' settings: fields, defaults and their checks, torch-free.

The config schema and the config check read them without torch, and the batched solvers
(:func:`~gpbal.control.newton.batched_gauss_newton`, :func:`~gpbal.control.optim.batched_lbfgs`) take their
defaults from them, so each default stands in one place. :mod:`gpbal.control.solvers` adds the solving.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["GaussNewtonSettings", "LBFGSSettings"]


def _check_common(name: str, max_iter: int, gtol: float, ftol: float) -> None:
    if not isinstance(max_iter, int) or max_iter < 1:
        raise ValueError(f"solver.max_iter must be an integer >= 1, got {max_iter!r} ({name})")
    if not gtol >= 0:
        raise ValueError(f"solver.gtol must be >= 0, got {gtol} ({name})")
    if not ftol >= 0:
        raise ValueError(f"solver.ftol must be >= 0, got {ftol} ({name})")


@dataclass(frozen=True)
class GaussNewtonSettings:
    """The settings of warm-started batched Gauss-Newton / Levenberg-Marquardt
    (:class:`~gpbal.control.solvers.GaussNewton`, :func:`~gpbal.control.newton.batched_gauss_newton`).

    Attributes:
        max_iter: iterations per control step. One warm-started iteration is the real-time fast path (at N = 800
            within 6.6e-6 of a converged solve on the Furuta, Table I unchanged against L-BFGS); the bikebot runs
            three (``robot.mpc.solver``).
        gtol: a problem stops once its gradient norm is below this.
        ftol: ... or once its predicted (Newton decrement) or accepted decrease is below ``ftol * (1 + |f|)``.
        trust_radius: largest change of any decision (rad/s^2, m/s^2) in one iteration, a trust region about the
            warm start (0: off).
        warm_damping: start each control step's damping where the previous step ended, so a problem whose
            quadratic model needed damping (a soft bound about to become active) does not pay the same rejected
            trials again at every step.
        gradient: ``linearised``: cost, gradient and matrix from the one linearised rollout, no autograd (``2 J^T
            W r``); the trials evaluate the mean path only and the objective leaves out ``tr(Q Sigma)`` (1e-6 of
            the bikebot's cost, docs/solver_profile.md). ``autograd``: backpropagation through the rollout of the
            full cost (33).
        final_gradient: evaluate the gradient at the last accepted point (diagnostics only; ``False`` saves one of
            three cost passes of a one-iteration step and reports ``grad_norm`` NaN for those problems).
    """

    max_iter: int = 1
    gtol: float = 1e-6
    ftol: float = 1e-10
    trust_radius: float = 0.0
    warm_damping: bool = True
    gradient: str = "linearised"
    final_gradient: bool = False

    def __post_init__(self) -> None:
        _check_common("GaussNewton", self.max_iter, self.gtol, self.ftol)
        if self.gradient not in ("autograd", "linearised"):
            raise ValueError(f"solver.gradient={self.gradient!r}; choose 'autograd' or 'linearised'")
        if not (self.trust_radius >= 0 and math.isfinite(self.trust_radius)):
            raise ValueError(f"solver.trust_radius must be a finite number >= 0 (0: off), "
                             f"got {self.trust_radius}")

    @property
    def linearised(self) -> bool:
        return self.gradient == "linearised"

@dataclass(frozen=True)
class LBFGSSettings:
    """The settings of warm-started batched L-BFGS on the full cost (33), autograd
    (:class:`~gpbal.control.solvers.LBFGS`, :func:`~gpbal.control.optim.batched_lbfgs`).

    Attributes:
        max_iter: iterations per control step (15 and 30 warm-started iterations gave the same closed loop,
            3.713 vs 3.710 deg, Furuta nominal, 4 runs x 10 s, at 2.6x less time).
        history: curvature pairs kept.
        gtol, ftol: as :class:`GaussNewtonSettings`' (``ftol`` on the accepted decrease).
    """

    max_iter: int = 15
    history: int = 8
    gtol: float = 1e-6
    ftol: float = 1e-10

    linearised = False

    def __post_init__(self) -> None:
        _check_common("LBFGS", self.max_iter, self.gtol, self.ftol)
        if not isinstance(self.history, int) or self.history < 1:
            raise ValueError(f"solver.history must be an integer >= 1, got {self.history!r}")
