"""The MPC's prediction model: the balance profile (25b) and the mean and covariance of theta (27), their rollouts
along a plan (step by step, or in parallel in time for a small batch), and the linearised rollout's sensitivities
to the decisions. It owns what outlives a solve: the decision-independent matrices (per horizon) and the
triangular-system workspaces; what one solve remembers is its :class:`~gpbal.control.execution.ExecutionPlan`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from gpbal.batched import small_matmul
from gpbal.control.execution import ExecutionPlan
from gpbal.control.linear import double_integrator
from gpbal.control.models import ControlModel
from gpbal.control.parallel_rollout import linear_recurrence, newton_rollout
from gpbal.control.settings import ExecutionSettings, MPCSettings

#: largest defect a parallel rollout may leave, relative to ``1 + max |state|`` of the path: two Newton iterations
#: from the linear prediction reach ~1e-12 on the bikebot circle, and the Furuta's defect stalls near 1e-10 (its
#: rounding floor at its state magnitudes)
PARALLEL_ROLLOUT_TOL = 1e-10


class Prediction:
    """(25b) and (27) for a :class:`~gpbal.control.models.ControlModel` at sample time ``dt``.

    Attributes:
        s: the MPC's settings (``covariance_form``; the batch regime from ``s.execution``).
        Fm, Gm / Fn, Gn: the double integrators of theta (``2m``) and of the balance profile (``2n``).
    """

    def __init__(self, model: ControlModel, settings: MPCSettings, dt: float) -> None:
        self.model, self.s, self.dt = model, settings, dt
        self.m, self.n = model.m, model.n
        self.Fm, self.Gm = double_integrator(self.m, dt)
        self.Fn, self.Gn = double_integrator(self.n, dt)
        self._cache: dict = {}  # decision-independent matrices, per horizon
        self._workspace: dict = {}  # buffers kept between solves (linear_recurrence's system matrices)

    @property
    def execution(self) -> ExecutionSettings:
        """``settings.execution``."""
        return self.s.execution

    def rollout(self, dec: Tensor, theta0: Tensor, alpha_dk: Tensor, with_cov: bool,
                guess: Tensor | None = None, jacobian: bool = False,
                plan: ExecutionPlan | None = None) -> tuple[Tensor, ...]:
        """Predict (25b), (27) under decisions ``dec`` (``B x (H+1) x m``).

        ``guess``: ``B x (H+2) x 2m`` prediction of the mean path (without ``with_cov``): the path is then solved
        for across the horizon at once (:func:`~gpbal.control.parallel_rollout.newton_rollout`), step by step
        only if that does not converge. ``jacobian``: a step-by-step mean rollout queries the model's Jacobian
        with the mean, for a linearisation that needs both. ``plan``: the solve's plan, which records the
        model queries (the last one is at the path returned) for the linearisation to reuse.

        Returns ``theta`` (``B x (H+2) x 2m``), ``sigma`` (``B x (H+2) x 2m x 2m``; ``None`` without ``with_cov``)
        and ``alpha_d`` (``B x (H+2) x 2n``).
        """
        if not with_cov:
            if guess is not None:
                FT, GT_acc, GT_w = self.joint_step(dec.dtype)
                ad = self.alpha_d_path(dec.reshape(dec.shape[0], -1), alpha_dk)  # (25b) is linear: exact already
                query = self.model.mean_jacobian if plan is None else (
                    lambda z: plan.record(z, self.model.mean_jacobian(z)))
                path = newton_rollout(query, torch.cat([guess, ad], dim=-1), dec, FT, GT_acc,
                                      dec[..., : self.n] @ GT_w, tol=PARALLEL_ROLLOUT_TOL, max_sweeps=4,
                                      workspace=self._workspace)
                if path is not None:
                    return path[..., : 2 * self.m], None, path[..., 2 * self.m :]
            return self.mean_rollout(dec, theta0, alpha_dk, jacobian, plan)
        m, n = self.m, self.n
        B, H1 = dec.shape[0], dec.shape[1]
        mu, ad = theta0, alpha_dk
        sig = theta0.new_zeros(B, 2 * m, 2 * m)
        mus, sigs, ads = [mu], [sig], [ad]
        for i in range(H1):
            w, u_f = dec[:, i, :n], dec[:, i, n:]
            z = torch.cat([mu, ad, w, u_f], dim=1)
            acc, cov_gp, J = self.model.theta_accel_jac(z)
            if self.s.covariance_form == "paper":  # (27b) as printed: no theta / gp cross terms
                sig = self.Fm @ sig @ self.Fm.T + self.Gm @ (J @ sig @ J.mT + cov_gp) @ self.Gm.T
            else:  # linearisation of theta(i+1) = F theta + G mu_gp(theta): (F + G J) Sigma (F + G J)^T
                A = self.Fm + self.Gm @ J
                sig = A @ sig @ A.mT + self.Gm @ cov_gp @ self.Gm.T
            mu, ad = self._advance(mu, ad, acc, w)
            mus.append(mu)
            sigs.append(sig)
            ads.append(ad)
        return torch.stack(mus, 1), torch.stack(sigs, 1), torch.stack(ads, 1)

    def mean_rollout(self, dec: Tensor, theta0: Tensor, alpha_dk: Tensor, jacobian: bool = False,
                     plan: ExecutionPlan | None = None) -> tuple[Tensor, None, Tensor]:
        """:meth:`rollout` of the mean (27a) and the profile (25b) only, as one joint state ``x = [theta, alpha_d]``
        (``B x (2m+2n)``) and ``x(i+1) = x(i) F^T + theta2_dot(i) G_acc^T + w(i) G_w^T``: the solver's trials and
        linearisations run it many times per control step, and at small ``B`` each step costs its number of
        tensor operations, so the step is one model call and two products. ``jacobian``: also query the model's
        Jacobians and record them in ``plan``."""
        m, n = self.m, self.n
        FT, GT_acc, GT_w = self.joint_step(dec.dtype)
        drive = dec[..., :n] @ GT_w  # B x (H+1) x (2m+2n): what w(i) adds to x(i+1), for all steps at once
        x = torch.cat([theta0, alpha_dk], dim=1)
        xs, zs, accs, jacs = [x], [], [], []
        for i in range(dec.shape[1]):
            z = torch.cat([x, dec[:, i]], dim=1)  # z(i) = (theta, alpha_d, w, u_f) is x(i) followed by dec(i)
            if jacobian:
                acc, J = self.model.mean_jacobian(z)
                zs.append(z)
                accs.append(acc)
                jacs.append(J)
            else:
                acc = self.model.theta_accel_mean(z)
            x = torch.addmm(torch.addmm(drive[:, i], x, FT), acc, GT_acc)
            xs.append(x)
        if jacobian:
            plan.record(torch.stack(zs, 1), (torch.stack(accs, 1), torch.stack(jacs, 1)))
        path = torch.stack(xs, 1)
        return path[..., : 2 * m], None, path[..., 2 * m :]

    def joint_step(self, dtype: torch.dtype) -> tuple[Tensor, Tensor, Tensor]:
        """``F^T`` (``s x s``), ``G_acc^T`` (``m x s``), ``G_w^T`` (``n x s``) of the joint state ``x = [theta,
        alpha_d]`` (``s = 2m+2n``): ``x(i+1) = x(i) F^T + theta2_dot(i) G_acc^T + w(i) G_w^T``."""
        def build() -> tuple[Tensor, Tensor, Tensor]:
            m = self.m
            F = torch.block_diag(self.Fm, self.Fn)
            G = torch.block_diag(self.Gm, self.Gn)  # (2m+2n) x (m+n): [theta2_dot, w] -> state
            return F.T.contiguous(), G[:, :m].T.contiguous(), G[:, m:].T.contiguous()

        return tuple(t.to(dtype) for t in self.cached("joint_step", build))

    def _advance(self, mu: Tensor, ad: Tensor, acc: Tensor, w: Tensor) -> tuple[Tensor, Tensor]:
        """One step of the mean (27a) and of the balance profile (25b): ``B x 2m``, ``B x 2n``."""
        return mu @ self.Fm.T + acc @ self.Gm.T, ad @ self.Fn.T + w @ self.Gn.T

    def alpha_d_path(self, flat: Tensor, alpha_dk: Tensor) -> Tensor:
        """``B x (H+2) x 2n``: the balance profile (25b) the decisions ``flat`` (``B x (H+1)m``) give from
        ``alpha_dk`` (``B x 2n``); (25b) is linear, so one product with a cached ``(D + 2n) x (H+2) 2n`` matrix
        ``[S_ad | Fn^i]^T``, no rollout (a trial's rollout asks for it: three operations, not two einsums' ~14)."""
        H1 = flat.shape[1] // self.m

        def build() -> Tensor:  # [d alpha_d(i) / d dec, Fn^i], i = 0 .. H+1, stacked over i and rows
            powers = [torch.eye(2 * self.n, dtype=torch.float64)]
            for _ in range(H1):
                powers.append(self.Fn @ powers[-1])
            M = torch.cat([self.alpha_d_sensitivity(H1), torch.stack(powers)], dim=-1)  # (H+2) x 2n x (D+2n)
            return M.reshape(-1, M.shape[-1]).T.contiguous()

        ad = torch.cat([flat.detach(), alpha_dk], dim=1) @ self.cached(("ad_map", H1), build).to(flat.dtype)
        return ad.view(flat.shape[0], H1 + 1, 2 * self.n)

    def alpha_d_sensitivity(self, H1: int) -> Tensor:
        """``(H+2) x 2n x D``: ``d alpha_d(i) / d dec``; (25b) is linear and fixed, so this is computed once."""
        m, n = self.m, self.n

        def build() -> Tensor:
            S = torch.zeros(H1 + 1, 2 * n, H1 * m, dtype=torch.float64)
            for i in range(H1):
                S[i + 1] = self.Fn @ S[i]
                S[i + 1, :, i * m : i * m + n] += self.Gn
            return S

        return self.cached(("sad", H1), build)

    def cached(self, key: object, build: Callable[[], Any]) -> Any:
        """``self._cache[key]``, built by ``build()`` on first use, outside inference mode: the cache outlives the
        solve that first asks for it (the linearised Gauss-Newton solve runs in ``torch.inference_mode``), and a
        tensor made in inference mode could neither enter a later autograd graph nor be written outside it."""
        if key not in self._cache:
            with torch.inference_mode(False):
                self._cache[key] = build()
        return self._cache[key]

    def linearised_path(self, flat: Tensor, theta0: Tensor, alpha_dk: Tensor,
                        known: tuple[Tensor, Tensor] | None = None, guess: Tensor | None = None,
                        plan: ExecutionPlan | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """The mean path, the balance profile and the state sensitivities at decisions ``flat`` (``B x D``):
        ``theta`` ``B x (H+2) x 2m``, ``alpha_d`` ``B x (H+2) x 2n``, ``S`` ``(H+2) x B x 2m x D``.

        ``known``: ``(theta, alpha_d)`` when already computed (the accepted trial's rollout); ``None``: rolled out
        here, from the prediction ``guess`` (``B x (H+2) x 2m``, see :meth:`rollout`) if given. ``plan``: the
        solve's (``None``: the plan of a batch of ``B``).
        """
        B = flat.shape[0]
        plan = ExecutionPlan.for_batch(B, self.execution) if plan is None else plan
        dec = flat.reshape(B, -1, self.m)
        if known is None:
            # a large batch is the GPs' arithmetic: query mean and Jacobian together, step by step, as the
            # sensitivities need both; a small one is its number of operations: mean path first (in parallel from
            # a guess), then all Jacobians in one batch
            fused = guess is None and plan.fused_jacobian
            theta, _, ad = self.rollout(dec, theta0, alpha_dk, with_cov=False, guess=guess, jacobian=fused,
                                        plan=plan)
        else:
            theta, ad = known
        return theta, ad, self.state_sensitivities(dec, theta, ad, self.alpha_d_sensitivity(dec.shape[1]), plan)

    def input_sensitivity(self, H1: int) -> Tensor:
        """``(H+1) x (2n+m) x D``: ``[S_ad(i); E_i]``, the sensitivities of step ``i``'s balance profile and of its
        decisions ``dec(i)`` (``E_i`` selects them) to all decisions: the inputs that drive the linearised rollout
        besides the state, stacked so that their term is one product per step."""
        def build() -> Tensor:
            E = torch.eye(H1 * self.m, dtype=torch.float64).view(H1, self.m, H1 * self.m)
            return torch.cat([self.alpha_d_sensitivity(H1)[:H1], E], dim=1)

        return self.cached(("input_sens", H1), build)

    def state_sensitivities(self, dec: Tensor, theta: Tensor, ad: Tensor, S_ad: Tensor,
                            plan: ExecutionPlan | None = None) -> Tensor:
        """``(H+2) x B x 2m x D``: ``d theta(i) / d dec`` along the mean path ``theta`` (``B x (H+2) x 2m``) with
        balance profile ``ad`` (``B x (H+2) x 2n``) under decisions ``dec`` (``B x (H+1) x m``).

        ``dmu(i+1) = (F + G J_theta(i)) dmu(i) + G [J_alpha(i) | J_dec(i)] [S_ad(i); E_i]``: the path is known, so
        the model's Jacobians at all ``H+1`` steps come from one batched query (a step-by-step query paid ~300
        small operations per horizon step at B = 1), the input term is one product with the cached
        ``[S_ad(i); E_i]`` (:meth:`input_sensitivity`), and only the ``2m x D`` recursion remains: step by step
        in place, or for a small batch (``plan.triangular_sensitivities``) one triangular solve. ``plan``: the
        solve's, whose recorded model query serves when it was at this path (``None``: the plan of a batch of
        ``B``, nothing recorded).
        """
        m = self.m
        B, H1 = dec.shape[:2]
        plan = ExecutionPlan.for_batch(B, self.execution) if plan is None else plan
        z = torch.cat([theta[:, :-1], ad[:, :-1], dec], dim=-1)  # B x (H+1) x (3m+2n): each step's inputs
        # time-major and contiguous, so that every step's blocks below are contiguous too (B = 1024: the
        # recursion read them strided, a gather of 1024 scattered 1.8 kB blocks per step)
        query = plan.recorded(z) or self.model.mean_jacobian(z)
        J = query[1].transpose(0, 1).contiguous()  # (H+1) x B x m x (3m+2n)
        A = self.Fm + small_matmul(self.Gm, J[..., : 2 * m])  # (H+1) x B x 2m x 2m
        G_in = small_matmul(self.Gm, J[..., 2 * m :])  # (H+1) x B x 2m x (2n+m): G [J_alpha | J_dec]
        E = self.input_sensitivity(H1).to(dec.dtype)
        S = dec.new_empty(H1 + 1, B, 2 * m, H1 * m)
        S[0] = 0.0
        if plan.triangular_sensitivities:
            # a small batch pays the H+1 steps' operations, not their arithmetic: one triangular solve for all
            # steps (~10 operations against ~5 per step; 3 linearisations per bikebot control step at B = 1)
            S[1:] = linear_recurrence(A.transpose(0, 1), (G_in @ E[:, None]).transpose(0, 1),
                                      self._workspace).transpose(0, 1)
            return S
        # the input terms written where the recursion accumulates them: S(i+1) = C(i) + A(i) S(i), in place
        torch.bmm(G_in.view(H1, B * 2 * m, -1), E, out=S[1:].view(H1, B * 2 * m, H1 * m))
        for i in range(1, H1):
            S[i + 1].baddbmm_(A[i], S[i])
        return S

    def full_jacobian(self, z: Tensor) -> Tensor:
        """``m x (3m+2n)`` Jacobian of the theta-acceleration mean at one point ``z``."""
        return self.model.mean_jacobian(z[None])[1][0]
