"""The MPC of Section IV-B, (25)-(34), batched over independent problems and solved through autograd.

Per problem, given the measured ``theta(k)``, ``alpha(k)``, the balance-profile start ``alpha_dk`` and the
reference preview ``theta_d(k..k+H+1)``, the decision variables ``w(k..k+H)`` (``n``) and ``u_f(k..k+H)``
(``m-n``) drive

- the desired internal trajectory (25b): ``alpha_d(i+1) = F_n alpha_d(i) + G_n w(i)``;
- the mean (27a) ``mu(i+1) = F_m mu(i) + G_m mu_gp(mu(i), alpha_d(i), w(i), u_f(i))`` and covariance (27b)
  ``Sigma(i+1) = F_m Sigma F_m^T + G_m (J Sigma J^T + Sigma_gp) G_m^T`` with ``J = d mu_gp / d theta``.

Cost (31)-(33): ``||alpha_dk||^2_Q2 + sum_i [||e_mu(i)||^2_Q1 + tr(Q1 Sigma(i)) + ||w||^2_R + ||u_f||^2_R]
+ ||e_mu(H+1)||^2_Q3 + tr(Q3 Sigma(H+1)) + nu ||Sigma_alpha(k)||``, where ``Sigma_alpha(k)`` is gp_alpha's
variance at ``(theta(k), alpha(k), v(k), u_f(k))`` and ``v(k)`` the inverse-dynamics input (17) that ``w(k)``
implies.

Departures from the paper (each measured; see README "Design decisions"):

- ``alpha_dk`` is not a free decision variable: it is the previous plan's ``alpha_d(k|k-1)`` (the shifted
  plan), so ``alpha_d`` is continuous. With ``alpha_dk`` free, model (11) treats a jump of ``alpha_d`` as
  free and the optimiser exploits it (DESIGN.md §6).
- The terminal weight covers the extended state ``[e_theta, alpha_d]``: ``Q3`` is the Riccati solution of the
  linearised extended model (the linearisation (38) plus (25b)), which Lemma 3 asks for; the paper's given
  ``Q3`` on ``e_theta`` alone is available (``terminal="given"``).
- A stage weight ``Q_alpha`` on ``alpha_d`` (small) and a soft bound ``|alpha_d1| <= alpha_d_max`` keep the
  plan inside the data region.
- Optional soft bounds the paper does not have: on the inputs the plan implies (``input_bound``; the bikebot
  uses it: without it the oracle fell in 22/96 circle runs, with it 0/96) and on the decisions against the
  GPs' training range (``data_bound``, off by default).

Structure: :class:`GPMPC` hands the problem (:class:`~gpbal.control.problem.MPCProblem`: the cost's value and,
from the linearised rollout, its gradient and Gauss-Newton matrix; over the prediction model
:class:`~gpbal.control.prediction.Prediction`) to the configured :class:`~gpbal.control.solvers.Solver`: batched
L-BFGS (:mod:`gpbal.control.optim`) or batched Gauss-Newton / Levenberg-Marquardt (:mod:`gpbal.control.newton`),
with the gradient from autograd (the full cost) or, ``GaussNewton(gradient="linearised")``, from the same
linearised rollout as the matrix (one pass, no autograd graph; the objective then leaves out the ``tr(Q Sigma)``
terms; the robots' default).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from gpbal.control.execution import ExecutionPlan, solver_problem
from gpbal.control.linear import solve_dare
from gpbal.control.models import ControlModel
from gpbal.control.optim import SolveResult
from gpbal.control.prediction import Prediction
from gpbal.control.problem import MPCProblem
from gpbal.control.settings import ExecutionSettings, MPCSettings
from gpbal.control.solvers import Solver

__all__ = ["GPMPC", "ExecutionSettings", "MPCSettings", "Plan"]


def _use_inductor_cache(path: str) -> None:
    """Point Inductor's caches (FX graphs, compiled kernels, autotuning) at ``path`` unless the user chose a
    directory with ``TORCHINDUCTOR_CACHE_DIR``.

    Inductor writes its per-user default (``/tmp/torchinductor_<user>``) into that variable the first time it
    asks for its cache directory, and anything in the process may have asked before this MPC is built (a
    ``setdefault`` then silently kept the default), so the default value counts as unset.
    """
    from torch._inductor.runtime.cache_dir_utils import default_cache_dir

    current = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if current is None or os.path.abspath(current) == os.path.abspath(default_cache_dir()):
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = os.path.abspath(path)


def _scaled_box(lo: Tensor, hi: Tensor, scale: float) -> tuple[Tensor, Tensor]:
    """The box ``[lo, hi]`` scaled by ``scale`` about its centre; infinite sides stay infinite."""
    mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
    finite = torch.isfinite(lo) & torch.isfinite(hi)
    return (torch.where(finite, mid - scale * half, lo), torch.where(finite, mid + scale * half, hi))


class Plan:
    """Solution of one batched MPC solve.

    Attributes:
        w: ``B x (H+1) x n``; u_f: ``B x (H+1) x (m-n)``.
        alpha_d: ``B x (H+2) x 2n`` planned balance profile (index 0 is ``alpha_dk``).
        theta: ``B x (H+2) x 2m`` predicted mean, computed on first access (a mean rollout through the GPs, as
            costly as one cost evaluation: the controller does not need it, so a control step does not pay for
            it; the covariance enters the solver's cost but is not recomputed for the returned plan).
        result: per-problem solver diagnostics.
    """

    def __init__(self, w: Tensor, u_f: Tensor, alpha_d: Tensor, result: SolveResult,
                 predict: Callable[[], Tensor] | Tensor) -> None:
        self.w, self.u_f, self.alpha_d, self.result = w, u_f, alpha_d, result
        self._theta = predict if isinstance(predict, Tensor) else None
        self._predict = None if isinstance(predict, Tensor) else predict

    @property
    def theta(self) -> Tensor:
        if self._theta is None:
            self._theta = self._predict()
        return self._theta

    def outside_inference(self) -> Plan:
        """This plan with its tensors made in ``torch.inference_mode`` cloned to normal ones, which the caller may
        write to or differentiate through (``theta`` too, when it is asked for)."""
        r = self.result
        result = dataclasses.replace(r, **{f.name: _normal(getattr(r, f.name)) for f in dataclasses.fields(r)})
        predict = self._predict
        theta = _normal(self._theta) if self._theta is not None else (lambda: _normal(predict()))
        return Plan(_normal(self.w), _normal(self.u_f), _normal(self.alpha_d), result, theta)


def _normal(value: Any) -> Any:
    """``value``, cloned to a normal tensor if it is an inference tensor (made in ``torch.inference_mode``)."""
    return value.clone() if isinstance(value, Tensor) and value.is_inference() else value


class GPMPC:
    """Batched MPC over a :class:`~gpbal.control.models.ControlModel` (robot-agnostic: m, n from the model): the
    problem (:class:`~gpbal.control.problem.MPCProblem` over a :class:`~gpbal.control.prediction.Prediction`)
    handed to the configured solver, one plan per solve."""

    def __init__(self, model: ControlModel, settings: MPCSettings, dt: float, terminal_frame=None,
                 u_low: Tensor | None = None, u_high: Tensor | None = None) -> None:
        """``terminal_frame``: optional ``theta_d (B x 2m) -> B x 2m x 2m`` rotation applied to the terminal error
        (``Robot.error_frame``), so a terminal weight linearised at the start stays valid along a turning path.
        ``u_low``, ``u_high``: ``m`` actuator limits ``[u_d, u_f]``, needed when ``settings.input_bound > 0``."""
        self.model, self.dt = model, dt
        self.terminal_frame = terminal_frame
        m, n = model.m, model.n
        self.m, self.n = m, n
        u_bounds = None
        if settings.input_bound > 0:
            if u_low is None or u_high is None:
                raise ValueError("controller.input_bound > 0 needs the robot's actuator limits u_low, u_high")
            lo, hi = (torch.as_tensor(u, dtype=torch.float64).reshape(-1) for u in (u_low, u_high))
            if lo.numel() != m or hi.numel() != m or not bool((hi > lo).all()):
                raise ValueError(f"actuator limits must be {m} values with u_high > u_low, got {lo} / {hi}")
            u_bounds = _scaled_box(lo, hi, settings.input_bound)
        box = model.decision_box() if settings.data_bound > 0 else None
        dec_bounds = None if box is None else _scaled_box(*box, settings.data_bound)
        settings.check_dimensions(m, n)
        self.pred = Prediction(model, settings, dt)
        self.problem = MPCProblem(self.pred, settings, u_bounds, dec_bounds, terminal_frame)
        self._s = settings
        compile = settings.execution.compile
        if compile and settings.execution.compile_cache_dir:
            _use_inductor_cache(settings.execution.compile_cache_dir)
        p = self.problem
        self._cost = torch.compile(p.cost_and_path, dynamic=False) if compile else p.cost_and_path
        self._gn_matrix = torch.compile(p.gauss_newton_matrix, dynamic=False) if compile else p.gauss_newton_matrix
        self._gn_terms = torch.compile(p.gauss_newton_terms, dynamic=False) if compile else p.gauss_newton_terms

    @property
    def s(self) -> MPCSettings:
        """The settings; set a new one (same weights and bounds) to change the solver or the execution."""
        return self._s

    @s.setter
    def s(self, settings: MPCSettings) -> None:
        self._s = self.pred.s = self.problem.s = settings

    @property
    def P_terminal(self) -> Tensor | None:
        """``(2m+2n)`` square terminal weight on ``[e_theta, alpha_d]`` (:meth:`set_terminal`)."""
        return self.problem.P_terminal

    @P_terminal.setter
    def P_terminal(self, P: Tensor | None) -> None:
        self.problem.P_terminal = P

    # the problem's and the prediction's parts that callers read (tests, benchmarks, the theory)
    Q1 = property(lambda self: self.problem.Q1)
    Qa = property(lambda self: self.problem.Qa)
    u_bounds = property(lambda self: self.problem.u_bounds)
    dec_bounds = property(lambda self: self.problem.dec_bounds)
    with_cov = property(lambda self: self.problem.with_cov)
    Fm = property(lambda self: self.pred.Fm)
    Gm = property(lambda self: self.pred.Gm)

    @property
    def _cache(self) -> dict:
        """The decision-independent matrices the prediction and the problem keep (read-only view)."""
        return {**self.pred._cache, **{("problem", k): v for k, v in self.problem._cache.items()}}

    def cost(self, *args: Tensor) -> Tensor:
        """:meth:`MPCProblem.cost`."""
        return self.problem.cost(*args)

    def cost_and_path(self, *args: Tensor, **kw: Any) -> tuple:
        """:meth:`MPCProblem.cost_and_path`."""
        return self.problem.cost_and_path(*args, **kw)

    def gauss_newton_terms(self, *args: Tensor, **kw: Any) -> tuple:
        """:meth:`MPCProblem.gauss_newton_terms`."""
        return self.problem.gauss_newton_terms(*args, **kw)

    def gauss_newton_matrix(self, *args: Tensor) -> Tensor:
        """:meth:`MPCProblem.gauss_newton_matrix`."""
        return self.problem.gauss_newton_matrix(*args)

    def rollout(self, *args: Tensor, **kw: Any) -> tuple:
        """:meth:`Prediction.rollout`."""
        return self.pred.rollout(*args, **kw)

    def linearised_path(self, *args: Tensor, **kw: Any) -> tuple:
        """:meth:`Prediction.linearised_path`."""
        return self.pred.linearised_path(*args, **kw)

    def alpha_d_path(self, flat: Tensor, alpha_dk: Tensor) -> Tensor:
        """:meth:`Prediction.alpha_d_path`."""
        return self.pred.alpha_d_path(flat, alpha_dk)

    def _plan_inputs(self, *args: Tensor) -> Tensor:
        return self.problem.plan_inputs(*args)

    def _implied_inputs(self, *args: Tensor) -> Tensor:
        return self.problem.implied_inputs(*args)

    @property
    def solver(self) -> Solver:
        """``settings.solver``."""
        return self.s.solver

    @property
    def execution(self) -> ExecutionSettings:
        """``settings.execution``."""
        return self.s.execution

    def execution_plan(self, B: int) -> ExecutionPlan:
        """The :class:`~gpbal.control.execution.ExecutionPlan` of a solve of ``B`` problems with these settings."""
        return ExecutionPlan.for_batch(B, self.execution, self.solver)

    def rolls_out_in_parallel(self, B: int) -> bool:
        """Whether a solve of ``B`` problems rolls its mean paths out in parallel in time (the plan's
        ``parallel_trials``: linearised Gauss-Newton, not compiled, ``B <= parallel_rollout_max_batch``)."""
        return self.execution_plan(B).parallel_trials

    @property
    def n_dec(self) -> int:
        """Decision variables per step: ``w`` (n) then ``u_f`` (m - n)."""
        return self.m

    def set_terminal(self, z_lin: Tensor) -> Tensor:
        """Terminal weight from the linearisation (38) of the extended model at ``z_lin`` (``3m+2n``).

        Returns the ``(2m+2n) x (2m+2n)`` weight on ``[e_theta, alpha_d]``.
        """
        m, n, s = self.m, self.n, self.s
        if s.terminal == "given":
            P = torch.zeros(2 * m + 2 * n, 2 * m + 2 * n, dtype=torch.float64)
            P[: 2 * m, : 2 * m] = torch.diag(torch.tensor(s.q3, dtype=torch.float64))
        else:
            J = self.pred.full_jacobian(z_lin)  # m x (3m+2n), columns (theta, alpha, alpha2_dot, u_f)
            J_theta, J_alpha = J[:, : 2 * m], J[:, 2 * m : 2 * m + 2 * n]
            J_w, J_uf = J[:, 2 * m + 2 * n : 2 * m + 3 * n], J[:, 2 * m + 3 * n :]
            A = torch.zeros(2 * m + 2 * n, 2 * m + 2 * n, dtype=torch.float64)
            A[: 2 * m, : 2 * m] = self.pred.Fm + self.pred.Gm @ J_theta
            A[: 2 * m, 2 * m :] = self.pred.Gm @ J_alpha
            A[2 * m :, 2 * m :] = self.pred.Fn
            Bm = torch.zeros(2 * m + 2 * n, m, dtype=torch.float64)
            Bm[: 2 * m, :n] = self.pred.Gm @ J_w
            Bm[: 2 * m, n:] = self.pred.Gm @ J_uf
            Bm[2 * m :, :n] = self.pred.Gn
            Q = torch.block_diag(self.Q1, self.Qa)
            R = torch.diag(torch.tensor([s.r_w] * n + [s.r_uf] * (m - n), dtype=torch.float64))
            P = solve_dare(A, Bm, Q, R)
        self.P_terminal = P
        return P

    @property
    def runs_in_inference_mode(self) -> bool:
        """Whether :meth:`solve` runs in ``torch.inference_mode``: the linearised Gauss-Newton solver (eager) never
        differentiates (``execution.inference_mode``)."""
        return self.execution_plan(1).inference_mode

    def solve(self, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, ref: Tensor, dec0: Tensor,
              warm: SolveResult | None = None, path0: Tensor | None = None) -> Plan:
        """One batched solve.

        Args:
            theta0: ``B x 2m`` measured theta(k); alpha0: ``B x 2n`` measured alpha(k).
            alpha_dk: ``B x 2n`` start of the balance profile.
            ref: ``B x (H+2) x 2m`` reference ``[theta_1d, theta_2d]`` at ``k .. k+H+1``.
            dec0: ``B x (H+1) x m`` warm start ``[w, u_f]``.
            warm: the previous control step's ``plan.result``: the solver's state carried from step to step
                (Gauss-Newton: its dampings, with ``warm_damping``; L-BFGS: its curvature scale); ``None``: cold.
            path0: ``B x (H+2) x 2m`` prediction of the mean path under ``dec0`` (the previous plan's, shifted):
                with a parallel rollout (``execution.parallel_rollout_max_batch``) the first linearisation starts
                its Newton iterations there instead of rolling out step by step; ignored otherwise.

        Returns:
            :class:`Plan` (of normal tensors, whichever mode the solver ran in).
        """
        if self.P_terminal is None:
            raise RuntimeError("GPMPC.set_terminal must be called before solve")
        plan = self.execution_plan(theta0.shape[0])
        args = (theta0, alpha0, alpha_dk, ref, dec0, warm, path0, plan)
        if not plan.inference_mode:
            return self._solve(*args)
        # bikebot B = 1, two iterations, the two modes alternating over 6 x 60 closed-loop steps in one process:
        # min / median of the run medians 18.9 / 25.9 ms under autograd's bookkeeping, 15.6 / 23.2 in inference mode
        with torch.inference_mode():
            plan_out = self._solve(*args)
        return plan_out.outside_inference()

    def _solve(self, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, ref: Tensor, dec0: Tensor,
               warm: SolveResult | None, path0: Tensor | None, plan: ExecutionPlan) -> Plan:
        """:meth:`solve` by its execution ``plan``, in whichever grad mode the caller chose."""
        B = theta0.shape[0]
        problem = solver_problem(self, plan, theta0, alpha0, alpha_dk, ref, path0, self._cost, self._gn_matrix,
                                 self._gn_terms)
        res = self.solver.solve(problem, dec0.reshape(B, -1), warm)
        dec = res.x.reshape(B, -1, self.m)
        memo = plan.memo

        def predict() -> Tensor:  # mean only: the covariance is not recomputed for the plan
            known = None if memo is None else memo.lookup(res.x, torch.arange(B))
            if known is not None:  # the solver evaluated the returned decisions: their path is known
                return known[0]
            with torch.no_grad():
                return self.pred.rollout(dec, theta0, alpha_dk, with_cov=False)[0]

        return Plan(w=dec[..., : self.n], u_f=dec[..., self.n :], alpha_d=self.pred.alpha_d_path(res.x, alpha_dk),
                    result=res, predict=predict)
