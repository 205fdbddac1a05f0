"""One solve's execution plan: the batch regime decided once per solve, and the state the solve keeps.

A solve of ``B`` problems runs in one of a few regimes, each measured faster where it is used
(:class:`~gpbal.control.settings.ExecutionSettings`):

- a small batch with the linearised solver (eager) rolls its trials' mean paths out in parallel in time, tries
  several dampings per trial call, and starts each trial's rollout from the linearisation's prediction;
- a large batch queries the model's mean and Jacobian together, step by step, when it linearises without a known
  path; a small one computes its sensitivities by one triangular solve;
- the linearised solver (eager) runs in ``torch.inference_mode``.

:class:`ExecutionPlan` holds those decisions, the :class:`~gpbal.control.parallel_rollout.PathMemo` of the solve's
paths, and the last model query that the linearisation may reuse; :func:`solver_problem` turns an
:class:`~gpbal.control.problem.MPCProblem` and one step's measurements into the
:class:`~gpbal.control.solvers.SolverProblem` a solver minimises. Nothing here outlives the solve (the prediction's
decision-independent matrices and workspaces do, and live in :class:`~gpbal.control.prediction.Prediction`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from gpbal.control.parallel_rollout import PathMemo
from gpbal.control.settings import ExecutionSettings
from gpbal.control.solvers import Solver, SolverProblem


@dataclass
class ExecutionPlan:
    """How a solve of ``B`` problems runs, and what it remembers while it runs.

    Attributes:
        B: problems in the solve.
        parallel_trials: trials roll their mean paths out in parallel in time (small batch, linearised solver,
            eager), from the linearisation's prediction.
        trials: dampings one trial call may try per problem (``execution.damping_trials`` with parallel trials).
        fused_jacobian: a linearisation without a known path queries the mean and the Jacobian together, step by
            step (large batch).
        triangular_sensitivities: the linearised rollout's sensitivities by one triangular solve (small batch)
            instead of ``H`` steps.
        inference_mode: the solve runs in ``torch.inference_mode`` (the linearised solver, eager).
        query_rows: a recorded model query of at most this many rows may be matched row by row (trials of
            several dampings of a small batch).
        memo: the solve's paths (linearised solver only).
        query: the last model query ``(z, (mean, Jacobian))`` of a rollout whose path a linearisation may start
            from; reused only at exactly that ``z`` (a bit-for-bit check: reusing it by bookkeeping instead would
            take Jacobians from batches of another composition, whose last bits differ).
    """

    B: int
    parallel_trials: bool
    trials: int
    fused_jacobian: bool
    triangular_sensitivities: bool
    inference_mode: bool
    query_rows: int
    memo: PathMemo | None = None
    query: tuple | None = field(default=None, repr=False)

    @classmethod
    def for_batch(cls, B: int, execution: ExecutionSettings, solver: Solver | None = None) -> ExecutionPlan:
        """The plan of a solve of ``B`` problems by ``solver`` (``None``: a rollout or linearisation outside a
        solve, which keeps no memo)."""
        small = B <= execution.parallel_rollout_max_batch
        linearised = solver is not None and solver.linearised
        parallel = linearised and not execution.compile and small
        trials = execution.damping_trials if parallel else 1
        return cls(B=B, parallel_trials=parallel, trials=trials,
                   fused_jacobian=not small, triangular_sensitivities=small,
                   inference_mode=execution.inference_mode and linearised and not execution.compile,
                   query_rows=execution.damping_trials * execution.parallel_rollout_max_batch,
                   memo=PathMemo(B, keep_sensitivities=parallel, slots=trials)
                   if linearised else None)

    def record(self, z: Tensor, out: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        """Remember the model query ``out = model.mean_jacobian(z)`` (``z`` ``B' x T x d``); returns ``out``."""
        self.query = (z, out)
        return out

    def recorded(self, z: Tensor) -> tuple[Tensor, Tensor] | None:
        """The recorded query's ``(mean, Jacobian)`` at ``z`` if it was made at exactly ``z`` (or, when it had at
        most ``query_rows`` rows, if every row of ``z`` was one of its rows: trials of several dampings)."""
        if self.query is None:
            return None
        last_z, (mean, jac) = self.query
        if last_z.shape == z.shape and bool((last_z == z).all()):
            return mean, jac
        if last_z.shape[0] <= self.query_rows and last_z.shape[1:] == z.shape[1:]:
            match = (last_z[None] == z[:, None]).flatten(2).all(-1)  # B x B_last
            if bool(match.any(1).all()):
                j = match.long().argmax(1)
                return mean[j], jac[j]
        return None


def solver_problem(mpc, plan: ExecutionPlan, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, ref: Tensor,
                   path0: Tensor | None, cost: Callable, gn_matrix: Callable, gn_terms: Callable) -> SolverProblem:
    """The :class:`SolverProblem` of one control step: the cost (and, for a linearised solver, its one-pass
    linearisation) of the rows' decisions, with the measurements ``theta0`` (``B x 2m``), ``alpha0``, ``alpha_dk``
    (``B x 2n``), the reference ``ref`` (``B x (H+2) x 2m``) and ``path0`` (``B x (H+2) x 2m``, the previous plan's
    mean path, shifted, or ``None``); ``cost``, ``gn_matrix``, ``gn_terms``: the problem's (maybe compiled)."""
    memo, pred = plan.memo, mpc.pred
    # the plan records the parallel rollouts' model queries; a compiled cost (no parallel trials) is not given it
    plan_kw = {"plan": plan} if plan.parallel_trials else {}

    def objective(x: Tensor, rows: Tensor) -> Tensor:
        guess = memo.guess(x, rows) if plan.parallel_trials else None
        total, theta, ad, kappa = cost(x, theta0[rows], alpha0[rows], alpha_dk[rows], ref[rows], guess=guess,
                                       **plan_kw)
        if memo is not None:
            with torch.no_grad():  # the memo keeps values, never a graph, whatever the caller's grad mode
                memo.store(x, rows, theta, ad, kappa)
        return total

    def linearise(x: Tensor, rows: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        known = memo.lookup(x, rows)
        guess = None
        if known is None and plan.parallel_trials and path0 is not None:
            guess = torch.cat([theta0[rows, None], path0[rows, 1:]], dim=1)  # the measured theta(k)
        path = pred.linearised_path(x, theta0[rows], alpha_dk[rows], known=None if known is None else known[:2],
                                    guess=guess, plan=plan)
        if known is None:
            memo.store(x, rows, path[0], path[1])
        memo.linearised(x, rows, path[0], path[2])
        return gn_terms(x, theta0[rows], alpha0[rows], alpha_dk[rows], ref[rows], path=path,
                        kappa=None if known is None else known[2])

    return SolverProblem(
        objective, lambda x, rows: gn_matrix(x, theta0[rows], alpha0[rows], alpha_dk[rows], ref[rows]),
        linearise=linearise if memo is not None else None, trials=plan.trials,
        compact=not mpc.execution.compile)  # a compiled cost keeps fixed shapes (no recompiles)
