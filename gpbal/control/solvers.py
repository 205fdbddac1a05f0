"""The MPC's solvers behind one protocol: what a solver gets from a problem, what it returns, and the two it has.

A :class:`Solver` minimises ``B`` independent problems at once from a warm start. It sees the problem only through
:class:`SolverProblem` (per-row costs, and, when the problem can give them, a Gauss-Newton matrix or a one-pass
linearisation), and it carries its own state from one control step to the next through the previous
:class:`~gpbal.control.optim.SolveResult` (Gauss-Newton: the Levenberg-Marquardt dampings; L-BFGS: the curvature
scale). Each solver is its own settings dataclass, so a Hydra node ``_target_: gpbal.control.solvers.GaussNewton``
(``conf/controller/solver/*.yaml``, or the robot's ``robot.mpc.solver``) builds it, and a solver written
elsewhere plugs in the same way (``tests/test_extending.py`` adds one from outside the package).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from gpbal.control.solver_settings import GaussNewtonSettings, LBFGSSettings

if TYPE_CHECKING:  # the settings are read by the config schema, which imports no torch
    from torch import Tensor

    from gpbal.control.optim import SolveResult

__all__ = ["GaussNewton", "LBFGS", "Solver", "SolverProblem"]


@dataclass
class SolverProblem:
    """A batched problem as a solver sees it.

    Attributes:
        objective: ``objective(x, rows)``: costs (``B'``) of the ``B' x D`` points ``x`` of problems ``rows``;
            differentiable (autograd) where the caller's grad mode allows it.
        curvature: ``curvature(x, rows)``: ``B' x D x D`` Gauss-Newton matrices.
        linearise: ``linearise(x, rows)``: ``(cost B', gradient B' x D, matrix B' x D x D)`` from one pass without
            autograd, or ``None`` when the problem has none.
        trials: rows per problem one trial call may take (dampings tried together; see
            :func:`~gpbal.control.newton.batched_gauss_newton`).
        compact: evaluate only the problems still in play (``False``: fixed shapes, for a compiled objective).
    """

    objective: Callable[[Tensor, Tensor], Tensor]
    curvature: Callable[[Tensor, Tensor], Tensor]
    linearise: Callable[[Tensor, Tensor], tuple[Tensor, Tensor, Tensor]] | None = None
    trials: int = 1
    compact: bool = True


@runtime_checkable
class Solver(Protocol):
    """Minimises a :class:`SolverProblem` from ``x0`` (``B x D``), warm-started by the previous result.

    ``linearised``: the solver takes cost, gradient and matrix from the problem's one-pass linearisation (no
    autograd; the MPC then runs it in inference mode and leaves the covariance terms out of the objective).
    """

    linearised: bool

    def solve(self, problem: SolverProblem, x0: Tensor, warm: SolveResult | None = None) -> SolveResult: ...


@dataclass(frozen=True)  # its own __init__: an unknown key is named against GaussNewton()
class GaussNewton(GaussNewtonSettings):
    """Warm-started batched Gauss-Newton / Levenberg-Marquardt (:func:`~gpbal.control.newton.batched_gauss_newton`)
    as a :class:`Solver`; its fields and defaults are :class:`~gpbal.control.solver_settings.GaussNewtonSettings`'."""

    def solve(self, problem: SolverProblem, x0: Tensor, warm: SolveResult | None = None) -> SolveResult:
        from gpbal.control.newton import batched_gauss_newton

        damping0 = warm.damping if warm is not None and self.warm_damping else None
        return batched_gauss_newton(
            problem.objective, problem.curvature, x0, max_iter=self.max_iter, gtol=self.gtol, ftol=self.ftol,
            compact=problem.compact, final_gradient=self.final_gradient,
            trust_radius=self.trust_radius if self.trust_radius > 0 else math.inf, damping0=damping0,
            linearise=problem.linearise if self.linearised else None, trials=problem.trials)


@dataclass(frozen=True)
class LBFGS(LBFGSSettings):
    """Warm-started batched L-BFGS (:func:`~gpbal.control.optim.batched_lbfgs`) on the full cost (33), autograd, as
    a :class:`Solver`; its fields and defaults are :class:`~gpbal.control.solver_settings.LBFGSSettings`'."""

    def solve(self, problem: SolverProblem, x0: Tensor, warm: SolveResult | None = None) -> SolveResult:
        from gpbal.control.optim import batched_lbfgs

        return batched_lbfgs(problem.objective, x0, max_iter=self.max_iter, history=self.history, gtol=self.gtol,
                             ftol=self.ftol, gamma0=None if warm is None else warm.gamma, compact=problem.compact)
