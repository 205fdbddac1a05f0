"""The MPC's cost (33) as a problem over blocks (:mod:`gpbal.control.cost_terms`): its value along a rollout (the
autograd path: L-BFGS, the trials, the checks) and, from the one linearised rollout, its value, exact gradient and
Gauss-Newton matrix without autograd, assembled from the blocks' linearisations
(:func:`gpbal.control.residuals.assemble`).

Every mean-path term is ``r^T W r`` of a residual the rollout computes, so with ``J = dr / d dec`` (the
sensitivities of the linearised rollout) ``2 J^T W r`` is its gradient and ``2 J^T W J`` approximates its Hessian.
The problem owns the caches of the decision-independent pieces (per horizon) and the order in which the pieces
are summed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from gpbal.control import cost_terms as ct
from gpbal.control.plan_context import PlanContext, implied_inputs, plan_inputs
from gpbal.control.prediction import Prediction
from gpbal.control.residuals import Constant, GradientOnly, assemble
from gpbal.control.settings import MPCSettings

#: the order the matrix and the gradient sum the blocks' pieces in (groups summed first; see ``assemble``): kept
#: as the closed loops were verified, as the result depends on it in the last bits; blocks not named here (and
#: every block added from outside, ``outside``) follow in the order they stand
GRAM_ORDER = (("tracking",), ("terminal",), ("profile", "effort"), ("profile_bound",), ("decision_bound",),
              ("input_bound",), ("outside",))
GRAD_ORDER = (("tracking",), ("profile",), ("effort", "terminal"), ("profile_bound",), ("decision_bound",),
              ("input_bound",), ("outside",))


class MPCProblem:
    """The cost (33) over a :class:`~gpbal.control.prediction.Prediction`, as named blocks.

    Args:
        pred: the prediction model (rollouts, sensitivities).
        settings: weights, bounds, nu-term, blocks from outside.
        u_bounds: the scaled actuator box of the implied inputs (``settings.input_bound``), or ``None``.
        dec_bounds: the scaled data box of the decisions (``settings.data_bound``), or ``None``.
        terminal_frame: optional ``theta_d (B x 2m) -> B x 2m x 2m`` rotation of the terminal error.
    """

    def __init__(self, pred: Prediction, settings: MPCSettings, u_bounds: tuple[Tensor, Tensor] | None,
                 dec_bounds: tuple[Tensor, Tensor] | None, terminal_frame=None) -> None:
        self.pred, self.model, self.s = pred, pred.model, settings
        self.m, self.n = m, n = pred.m, pred.n
        self.u_bounds, self.dec_bounds, self.terminal_frame = u_bounds, dec_bounds, terminal_frame
        f64 = torch.float64
        q1, q_alpha = torch.tensor(settings.q1, dtype=f64), torch.tensor(settings.q_alpha, dtype=f64)
        self.Q1, self.Qa = torch.diag(q1), torch.diag(q_alpha)
        #: ``m`` input weights ``R`` on one step's decisions ``[w, u_f]``
        self.r_dec = torch.tensor([settings.r_w] * n + [settings.r_uf] * (m - n), dtype=f64)
        # the covariance terms are part of the solver's objective only when autograd differentiates them
        self.with_cov = settings.covariance and not pred.model.deterministic and not settings.solver.linearised
        self.terminal = ct.Terminal()
        blocks: dict[str, ct.Block] = {
            "tracking": ct.Tracking(torch.diagonal(self.Q1)), "terminal": self.terminal,
            "profile": ct.BalanceProfile(torch.diagonal(self.Qa)), "effort": ct.Effort(self.r_dec),
            "start": ct.StartProfile(torch.tensor(settings.q2, dtype=f64)),
            "profile_bound": ct.ProfileBound(settings.alpha_d_max, settings.alpha_d_weight, n)}
        if dec_bounds is not None:
            blocks["decision_bound"] = ct.DecisionBound(*dec_bounds, settings.input_weight)
        for i, block in enumerate(settings.cost_blocks):
            blocks[f"outside.{i}"] = ct.Outside(block)
        if self.with_cov:
            blocks["stage_covariance"] = ct.StageCovariance(self.Q1)
            blocks["terminal_covariance"] = ct.TerminalCovariance(self.terminal, m)
        if u_bounds is not None:
            blocks["input_bound"] = ct.InputBound(*u_bounds, settings.input_weight)
        if settings.nu > 0 and not self.model.deterministic:
            blocks["variance"] = ct.Variance(self.model, settings.nu, settings.nu_horizon, settings.nu_scale, m)
        #: the blocks by name, in the order their values are summed (the stage blocks' in one product first)
        self.blocks = blocks
        self._stage = [b for b in blocks.values() if b.weights is not None]
        self._stage_weights = torch.cat([b.weights for b in self._stage])
        self._others = [b for b in blocks.values() if b.weights is None]
        self._gram_order, self._grad_order = self._groups(GRAM_ORDER), self._groups(GRAD_ORDER)
        self._cache: dict = {}  # decision-independent pieces, per horizon

    @property
    def P_terminal(self) -> Tensor | None:
        """``(2m+2n)`` square terminal weight on ``[e_theta, alpha_d]`` (set by ``GPMPC.set_terminal``)."""
        return self.terminal.P

    @P_terminal.setter
    def P_terminal(self, P: Tensor | None) -> None:
        self.terminal.P = P

    def _groups(self, order: Sequence[tuple[str, ...]]) -> list[tuple[str, ...]]:
        named = {name for group in order for name in group}
        groups = []
        for group in order:
            if group == ("outside",):
                groups += [(name,) for name in self.blocks if name.startswith("outside.")]
            else:
                groups.append(group)
        return groups + [(name,) for name in self.blocks if name not in named and not name.startswith("outside.")]

    def cached(self, key: object, build: Callable[[], Any]) -> Any:
        """``build()`` once per key, outside inference mode (:meth:`Prediction.cached`)."""
        if key not in self._cache:
            with torch.inference_mode(False):
                self._cache[key] = build()
        return self._cache[key]

    def context(self, dec: Tensor, theta: Tensor, ad: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor,
                ref: Tensor, **kw: Any) -> PlanContext:
        """The :class:`PlanContext` of decisions ``dec`` (``B x (H+1) x m``, the tensor the rollout was computed
        from: autograd then sums every block's gradient into one node, in the order the closed loops were verified
        with) on the rollout ``theta``, ``ad``."""
        s = self.s
        return PlanContext(dec, theta, ad, ref, theta0, alpha0, alpha_dk, self.model, (s.k_p, s.k_d, s.eps),
                           self.cached, self.terminal_frame, **kw)

    def value(self, ctx: PlanContext) -> Tensor:
        """``B``: the cost's value on ``ctx``, the blocks summed in order (on the linearised pass, without the
        covariance blocks, which are not there)."""
        stage = torch.cat([b.stage(ctx) for b in self._stage], dim=-1)
        total = (stage.pow(2) @ self._stage_weights).sum(1)  # diagonal weights: one product (every trial pays it)
        for block in self._others:
            total = block.add_value(total, ctx)
        return total

    def cost(self, flat: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, ref: Tensor) -> Tensor:
        """Per-problem cost (33) of decisions ``flat`` (``B x (H+1)m``); ``ref`` is ``B x (H+2) x 2m``."""
        return self.cost_and_path(flat, theta0, alpha0, alpha_dk, ref)[0]

    def cost_and_path(self, flat: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, ref: Tensor,
                      guess: Tensor | None = None, plan=None) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """:meth:`cost` (``B``) and the path it was computed on: mean ``B x (H+2) x 2m``, balance profile
        ``B x (H+2) x 2n`` and gp_alpha's mean along the plan's inputs ``B x (H+1) x n`` (``None`` when no block
        asked for it); ``guess``: a prediction of the mean path, ``plan``: the solve's
        :class:`~gpbal.control.execution.ExecutionPlan` (see :meth:`Prediction.rollout`)."""
        dec = flat.reshape(flat.shape[0], -1, self.m)
        theta, sigma, ad = self.pred.rollout(dec, theta0, alpha_dk, with_cov=self.with_cov, guess=guess, plan=plan)
        ctx = self.context(dec, theta, ad, theta0, alpha0, alpha_dk, ref, sigma=sigma)
        return self.value(ctx), theta, ad, ctx.known_kappa

    def plan_inputs(self, dec: Tensor, theta: Tensor, ad: Tensor, theta0: Tensor, alpha0: Tensor,
                    alpha_dk: Tensor) -> Tensor:
        """:func:`gpbal.control.plan_context.plan_inputs` with this problem's gains."""
        s = self.s
        return plan_inputs(dec, theta, ad, theta0, alpha0, alpha_dk, self.n, (s.k_p, s.k_d, s.eps))

    def implied_inputs(self, z: Tensor, kappa: Tensor, dec: Tensor) -> Tensor:
        """:func:`gpbal.control.plan_context.implied_inputs`."""
        return implied_inputs(z, kappa, dec, self.n)

    def gauss_newton_matrix(self, flat: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor,
                            ref: Tensor) -> Tensor:
        """Gauss-Newton matrix ``2 J^T W J`` (``B x D x D``) of the cost's mean-path terms at ``flat`` (``B x D``).

        ``J`` stacks the sensitivities of the blocks' residuals to the decisions, from the linearised rollout
        ``dmu(i+1) = F dmu(i) + G (J_theta dmu + J_alpha dalpha_d + J_w dw + J_uf du_f)``. The covariance terms and
        ``nu ||Sigma_alpha||`` are left out of the matrix (they are ~1e-4 of the cost) but not out of the gradient
        the solver uses.

        Args:
            flat: ``B x (H+1)m`` decisions; theta0: ``B x 2m``; alpha0, alpha_dk: ``B x 2n``;
                ref: ``B x (H+2) x 2m``.
        """
        return self.gauss_newton_terms(flat, theta0, alpha0, alpha_dk, ref, with_gradient=False)[2]

    def gauss_newton_terms(self, flat: Tensor, theta0: Tensor, alpha0: Tensor, alpha_dk: Tensor, ref: Tensor,
                           with_gradient: bool = True, path: tuple[Tensor, Tensor, Tensor] | None = None,
                           kappa: Tensor | None = None) -> tuple[Tensor | None, Tensor | None, Tensor]:
        """Cost, exact gradient and Gauss-Newton matrix of the blocks from one linearised rollout, without autograd
        through the horizon.

        The covariance terms ``tr(Q Sigma)`` are not part of this objective (their gradient needs the GP's second
        derivatives at every step); ``nu``'s term enters with its exact gradient (with ``nu_horizon="step"`` it
        depends on ``w(k)``, ``u_f(k)`` only). The value equals :meth:`cost` without the covariance terms (the
        objective of ``GaussNewton(gradient="linearised")``).

        Args:
            flat: ``B x (H+1)m`` decisions; theta0: ``B x 2m``; alpha0, alpha_dk: ``B x 2n``;
                ref: ``B x (H+2) x 2m``.
            with_gradient: ``False``: the matrix only (value and gradient ``None``).
            path: ``Prediction.linearised_path`` at ``flat`` when already computed; ``None``: computed here.
            kappa: gp_alpha's mean along the plan's inputs (``B x (H+1) x n``) when already computed (the trial
                that evaluated ``flat``); ``None``: queried here when a block needs it.

        Returns:
            ``(cost B, gradient B x D, matrix B x D x D)``.
        """
        B, D = flat.shape
        S_ad = self.pred.alpha_d_sensitivity(D // self.m)
        theta, ad, S_theta = self.pred.linearised_path(flat, theta0, alpha_dk) if path is None else path
        ctx = self.context(flat.reshape(B, -1, self.m), theta, ad, theta0, alpha0, alpha_dk, ref, S_theta=S_theta,
                           S_ad=S_ad, kappa=kappa, with_gradient=with_gradient)
        lin = {name: block.linearise(ctx) for name, block in self.blocks.items()}

        def groups(order: list[tuple[str, ...]]) -> list[list]:
            picked = ([lin[name] for name in group if lin.get(name) is not None] for group in order)
            return [g for g in picked if g and not isinstance(g[0], GradientOnly)]

        gradient_only = [t for t in lin.values() if isinstance(t, GradientOnly)]
        grad, Hm = assemble(groups(self._gram_order), groups(self._grad_order), gradient_only, B, D, flat.dtype,
                            self._constant_gram, with_gradient)
        if not with_gradient:
            return None, None, Hm
        return self.value(ctx), grad, Hm

    def _constant_gram(self, group: Sequence[Constant]) -> Tensor:
        """``D x D``: the sum of the decision-independent blocks' matrices, built once per horizon."""
        def build() -> Tensor:
            total = group[0].gram()
            for t in group[1:]:
                total = total + t.gram()
            return total

        return self.cached(("const",) + tuple(t.key for t in group), build)
