"""Cached GP posterior for control: mean, variance and the mean's Jacobian for batched raw-unit queries.

Implements (7a)-(7b) per output j with the SE kernel k(x, x') = s_j exp(-|S_j^(1/2)(x - x')|^2 / 2):

    mu_j(x)    = k_j(X, x)^T alpha_j,            alpha_j = (K_j + sigma_j^2 I)^-1 y_j
    Sigma_j(x) = s_j - |L_j^-1 k_j(X, x)|^2,     L_j L_j^T = K_j + sigma_j^2 I

plus dmu_j/dx = -sum_i alpha_ji k_ji S_j (x - x_i) in closed form. Everything is built from batched
matmuls over the ``p`` outputs; a query batch costs one ``p x Q x N`` kernel block, no ``Q x Q``
covariance. The variance uses one triangular solve with the cached factor (half the flops of a GEMM
with an explicit ``L^-1``, and measured faster on this CPU at N = 800, Q = 7168). All operations are
plain differentiable torch ops, so the MPC can backpropagate through mean, variance and Jacobian
with respect to the query.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from gpbal.gp.reduced_mean import reduced_mean
from gpbal.gp.se_query import se_kernel, se_query, se_query_constants, se_query_nograd, se_reduced

__all__ = ["GPPredictor", "cholesky_with_jitter"]


def cholesky_with_jitter(a: Tensor, jitters: tuple[float, ...], what: str) -> tuple[Tensor, float]:
    """Cholesky factor of a batch of SPD matrices, adding diagonal jitter only if needed.

    Args:
        a: ``... x N x N`` symmetric matrices.
        jitters: increasing jitters to try after the plain factorisation fails.
        what: name used in the error message (e.g. the GP's name).

    Returns:
        ``(L, jitter)``: lower factor ``... x N x N`` and the jitter that was added (0.0 if none).
    """
    eye = torch.eye(a.shape[-1], dtype=a.dtype, device=a.device)
    for jitter in (0.0, *jitters):
        chol, info = torch.linalg.cholesky_ex(a + jitter * eye if jitter else a)
        if not bool(info.any()):
            return chol, float(jitter)
    raise RuntimeError(
        f"{what}: Cholesky of K + sigma^2 I failed even with jitter up to {max(jitters, default=0.0)}"
    )


def _sq_dist(a: Tensor, b: Tensor, b_sq: Tensor) -> Tensor:
    """``p x Q x N`` squared distances from ``a`` (``p x Q x d``) to ``b`` (``p x N x d``, norms ``b_sq``)."""
    a_sq = a.pow(2).sum(-1, keepdim=True)
    return torch.baddbmm(a_sq + b_sq.unsqueeze(-2), a, b.mT, alpha=-2.0).clamp_min(0.0)


def se_train_kernel(scaled: Tensor, scaled_sq: Tensor, outputscale: Tensor) -> Tensor:
    """``p x N x N`` SE kernel ``K`` of the lengthscale-scaled training inputs ``scaled`` (``p x N x d``, squared
    norms ``scaled_sq``, ``p x N``) with outputscales ``p``; the diagonal is exactly the outputscale (the
    rounding of the expanded squared distance is removed there)."""
    sq = _sq_dist(scaled, scaled, scaled_sq)
    sq.diagonal(dim1=-2, dim2=-1).zero_()
    return outputscale.reshape(-1, 1, 1) * torch.exp(-0.5 * sq)


def checked_noise_scale(noise_scale: Tensor, p: int, n: int, name: str) -> Tensor:
    """``noise_scale`` (``N`` or ``p x N`` factors on the noise variance per training sample) as a float64
    ``p x N`` tensor; ``ValueError`` naming ``name`` unless every factor is finite and > 0."""
    scale = torch.as_tensor(noise_scale, dtype=torch.float64).expand(p, n).clone()
    if not bool((scale > 0).all()) or not bool(torch.isfinite(scale).all()):
        raise ValueError(f"{name}: noise_scale must be finite and > 0, got min {float(scale.min())}")
    return scale


class GPPredictor(nn.Module):
    """Exact posterior of ``p`` independent SE-kernel GPs, queried in raw units.

    Build it with :meth:`from_hyperparameters` (or ``TrainedGP.predictor()``). Buffers are detached
    constants; gradients flow only to the query ``x``.

    Attributes:
        input_names: the ``d`` input column names, in query order.
        output_names: the ``p`` output names.
        jitter: diagonal jitter that the Cholesky needed (0.0 normally).
    """

    def __init__(
        self,
        train_z: Tensor,
        alpha: Tensor,
        chol: Tensor,
        lengthscale: Tensor,
        outputscale: Tensor,
        noise: Tensor,
        x_mean: Tensor,
        x_std: Tensor,
        y_mean: Tensor,
        y_std: Tensor,
        input_names: list[str],
        output_names: list[str],
        jitter: float = 0.0,
        sample_noise: Tensor | None = None,
    ) -> None:
        """Store the caches; shapes in standardised units: ``train_z`` N x d, ``alpha`` p x N,
        ``chol`` p x N x N, ``lengthscale`` p x d, ``outputscale``/``noise`` p; ``x_*`` d, ``y_*`` p;
        ``sample_noise`` p x N, each training sample's noise variance when they differ (``chol`` is then of
        ``K + diag(sample_noise)``; ``noise`` stays the one a query's ``include_noise`` adds)."""
        super().__init__()
        p, d = lengthscale.shape
        if len(input_names) != d or len(output_names) != p:
            raise ValueError(f"names {input_names}/{output_names} do not match lengthscale shape {(p, d)}")
        self.input_names = list(input_names)
        self.output_names = list(output_names)
        self.jitter = float(jitter)
        scaled = train_z.unsqueeze(0) / lengthscale.unsqueeze(1)
        self.register_buffer("train_scaled", scaled.contiguous())  # p x N x d, inputs / lengthscale
        self.register_buffer("train_sq", scaled.pow(2).sum(-1))  # p x N
        self.register_buffer("alpha", alpha.contiguous())  # p x N
        self.register_buffer("chol", chol.contiguous())  # p x N x N
        self.register_buffer("var_basis", None)  # p x N x r when the low-rank variance is on
        # p x r x d, p x r, p x r when the reduced mean is on (use_reduced_mean): the mean's centres and weights
        self.register_buffer("mean_centres", None)
        self.register_buffer("mean_centres_sq", None)
        self.register_buffer("mean_weights", None)
        self.register_buffer("outputscale", outputscale.reshape(p))
        self.register_buffer("noise", noise.reshape(p))
        self.register_buffer("sample_noise", None if sample_noise is None else sample_noise.reshape(p, -1))
        self.register_buffer("lengthscale", lengthscale)  # standardised units
        self.register_buffer("x_mean", x_mean)
        self.register_buffer("query_scale", 1.0 / (x_std.unsqueeze(0) * lengthscale))  # p x d, raw -> scaled
        self.register_buffer("y_mean", y_mean)
        self.register_buffer("y_std", y_std)
        self._constants: dict = {}  # decision-independent query factors (:meth:`_query_constants`)
        self._workspace: dict = {}  # the kernel-block buffer no-graph queries reuse (se_query_nograd)

    @classmethod
    def from_hyperparameters(
        cls,
        train_z: Tensor,
        train_y: Tensor,
        lengthscale: Tensor,
        outputscale: Tensor,
        noise: Tensor,
        x_transform: nn.Module,
        y_transform: nn.Module,
        input_names: list[str],
        output_names: list[str],
        jitters: tuple[float, ...] = (1e-8, 1e-6, 1e-4),
        name: str = "GP",
        noise_scale: Tensor | None = None,
    ) -> GPPredictor:
        """Factorise ``K + sigma^2 I`` (``K + sigma^2 diag(noise_scale)``) and cache ``alpha``.

        Args:
            train_z: ``N x d`` standardised training inputs.
            train_y: ``N x p`` standardised training targets.
            lengthscale: ``p x d``; outputscale, noise: ``p`` (standardised units).
            x_transform, y_transform: the :class:`~gpbal.gp.transforms.Standardizer` pair.
            input_names, output_names: column names.
            jitters: escalating jitters tried if the Cholesky fails.
            name: GP name for error messages.
            noise_scale: ``p x N`` positive factors on ``noise`` per training sample (samples of different
                noise levels, e.g. closed-loop samples beside the open-loop pool); None: one level.
        """
        sample_noise = None
        if noise_scale is not None:
            scale = checked_noise_scale(noise_scale, lengthscale.shape[0], train_z.shape[0], name)
            sample_noise = noise.reshape(-1, 1).detach() * scale
        with torch.no_grad():
            scaled = train_z.unsqueeze(0) / lengthscale.unsqueeze(1)
            k = se_train_kernel(scaled, scaled.pow(2).sum(-1), outputscale)
            k.diagonal(dim1=-2, dim2=-1).add_(noise.reshape(-1, 1) if sample_noise is None else sample_noise)
            chol, jitter = cholesky_with_jitter(k, jitters, name)
            alpha = torch.cholesky_solve(train_y.mT.unsqueeze(-1), chol).squeeze(-1)
        return cls(
            train_z, alpha, chol, lengthscale.detach(), outputscale.detach(), noise.detach(),
            x_transform.mean.clone(), x_transform.std.clone(),
            y_transform.mean.clone(), y_transform.std.clone(),
            input_names, output_names, jitter, sample_noise,
        )  # fmt: skip

    # ------------------------------------------------------------------------------------------ queries
    @property
    def num_inputs(self) -> int:
        return int(self.train_scaled.shape[-1])

    @property
    def num_outputs(self) -> int:
        return int(self.alpha.shape[0])

    @property
    def raw_lengthscale(self) -> Tensor:
        """``p x d`` lengthscales in raw input units (S_j = diag(1 / l_j^2) in (7))."""
        return 1.0 / self.query_scale

    @property
    def raw_outputscale(self) -> Tensor:
        """``p`` signal variances sigma_f^2 in raw output units squared."""
        return self.outputscale * self.y_std.pow(2)

    @property
    def raw_noise(self) -> Tensor:
        """``p`` noise variances sigma^2 in raw output units squared."""
        return self.noise * self.y_std.pow(2)

    def _scaled(self, x: Tensor) -> tuple[Tensor, torch.Size]:
        """Lengthscale-scaled queries ``p x Q x d`` for raw ``... x d`` queries, and the batch shape."""
        if x.shape[-1] != self.num_inputs:
            raise ValueError(
                f"GPPredictor expects queries ... x {self.num_inputs} (inputs {self.input_names}), "
                f"got shape {tuple(x.shape)}"
            )
        batch = x.shape[:-1]
        if x.dtype != self.alpha.dtype or x.device != self.alpha.device:
            x = x.to(dtype=self.alpha.dtype, device=self.alpha.device)
        return (x.reshape(1, -1, self.num_inputs) - self.x_mean) * self.query_scale.unsqueeze(1), batch

    def _kernel(self, x: Tensor) -> tuple[Tensor, Tensor, torch.Size]:
        """Scaled queries ``p x Q x d`` and kernel block ``p x Q x N`` for raw ``... x d`` queries."""
        s, batch = self._scaled(x)
        return s, se_kernel(s, self.train_scaled, self.train_sq, self.outputscale), batch

    def _variance(self, k: Tensor, include_noise: bool) -> Tensor:
        """``p x Q`` variance (standardised units) from the kernel block (low rank when the basis is set)."""
        return self._latent_to_var(self.outputscale.unsqueeze(-1) - se_reduced(k, self.var_basis, self.chol)[0],
                                   include_noise)

    def _latent_to_var(self, latent: Tensor, include_noise: bool) -> Tensor:
        """``p x Q`` ``s_f - k^T (K + s^2 I)^-1 k`` -> variance clamped at 0, plus the noise if asked."""
        var = latent.clamp_min(0.0)
        return var + self.noise.unsqueeze(-1) if include_noise else var

    def _query(self, x: Tensor, want_jac: bool, want_var: bool,
               include_noise: bool = False) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """Raw-unit mean ``... x p``, Jacobian ``... x p x d`` and variance ``... x p`` (None when not wanted)
        through the fused query of :mod:`gpbal.gp.se_query` (hand-derived backward); with the reduced mean on, the
        mean and Jacobian come from its centres and the variance (if wanted) from a second, full query."""
        s, batch = self._scaled(x)
        grad = torch.is_grad_enabled() and s.requires_grad
        reduced = self.mean_weights is not None
        mu, jac, latent = self._fused(s, want_jac, want_var and not reduced, grad, reduced)
        if want_var and reduced:
            latent = self._fused(s, False, True, grad, False)[2]
        mean = torch.addcmul(self.y_mean, self._out(mu, batch), self.y_std)
        var = None
        if want_var:
            var = self._out(self._latent_to_var(latent, include_noise), batch) * self.y_std.pow(2)
        if want_jac:
            jac = (jac * (self.query_scale.unsqueeze(1) * self.y_std.reshape(-1, 1, 1))).transpose(0, 1)
            jac = jac.reshape(*batch, self.num_outputs, self.num_inputs)
        return mean, jac, var

    def _fused(self, s: Tensor, want_jac: bool, want_var: bool, grad: bool,
               reduced: bool) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """Standardised ``mu``, ``dmu/ds``, latent variance of scaled queries ``s`` (``p x Q x d``) on the training
        inputs, or on the reduced mean's centres (``reduced``, no variance)."""
        if grad:
            return se_query(s, *self._mean_basis(reduced), self.outputscale, self.chol,
                            None if reduced else self.var_basis, want_jac, want_var and not reduced)
        # nothing to differentiate: the same formulas on cached factors, no autograd node (a third of the ops)
        return se_query_nograd(s, *self._query_constants(want_jac, want_var, reduced), self.outputscale, self.chol,
                               want_jac, want_var, workspace=self._workspace)

    def _mean_basis(self, reduced: bool) -> tuple[Tensor, Tensor, Tensor]:
        """``(points p x r x d, squared norms p x r, weights p x r)`` the mean is a kernel sum over: the reduced
        mean's centres, or all training inputs with ``alpha``."""
        if reduced:
            return self.mean_centres, self.mean_centres_sq, self.mean_weights
        return self.train_scaled, self.train_sq, self.alpha

    def _query_constants(self, want_jac: bool, want_var: bool, reduced: bool = False) -> tuple[Tensor, Tensor, bool]:
        """The query-independent factors of :func:`~gpbal.gp.se_query.se_query_nograd`, built once per kind of
        query (cleared when the variance basis or the reduced mean changes)."""
        lowrank = want_var and self.var_basis is not None and not reduced
        key = (want_jac, lowrank, reduced, self.alpha.dtype)
        if key not in self._constants:
            x_aug, cols = se_query_constants(*self._mean_basis(reduced), self.outputscale,
                                             self.var_basis if lowrank else None, want_jac)
            self._constants[key] = (x_aug, cols, lowrank)
        return self._constants[key]

    def use_reduced_mean(self, max_error: float = 1e-5, n_check: int = 2000, seed: int = 0) -> dict:
        """Serve the mean and its Jacobian from ``r`` of the ``N`` training inputs (:mod:`gpbal.gp.reduced_mean`):
        ``mu(x) ~= k(x, Z) K_ZZ^-1 K_ZX alpha``, ``r`` the smallest power-of-two multiple of 8 whose largest error
        against the exact mean is below ``max_error`` (standardised output units) on the training inputs and
        ``n_check`` points uniform in their bounding box. The variance is untouched. A GP that needs ``r = N``
        keeps the exact mean.

        Returns ``{"rank", "max_error", "max_jacobian_error"}`` as measured (rank N: exact).
        """
        with torch.no_grad():
            self.use_exact_mean()
            s, _ = self._scaled(self._check_points(n_check, seed))
            red = reduced_mean(self.train_kernel(), self.train_scaled, self.alpha, self.outputscale, self.lengthscale,
                               s, max_error)
            if red is None:
                return {"rank": int(self.alpha.shape[-1]), "max_error": 0.0, "max_jacobian_error": 0.0}
            self.mean_centres, self.mean_centres_sq, self.mean_weights = red.centres, red.centres_sq, red.weights
        return {"rank": red.rank, "max_error": red.max_error, "max_jacobian_error": red.max_jacobian_error}

    def use_exact_mean(self) -> None:
        """Serve the mean from all training inputs again (undo :meth:`use_reduced_mean`)."""
        self.mean_centres = self.mean_centres_sq = self.mean_weights = None
        self._constants.clear()

    def _check_points(self, n_check: int, seed: int) -> Tensor:
        """``(N + n_check) x d`` raw points: the training inputs and ``n_check`` uniform in their bounding box."""
        x_train = self.train_inputs_raw()
        g = torch.Generator().manual_seed(seed)
        lo, hi = x_train.min(0).values, x_train.max(0).values
        return torch.cat([x_train, lo + (hi - lo) * torch.rand(n_check, x_train.shape[1], generator=g,
                                                              dtype=x_train.dtype)])

    def use_lowrank_variance(self, max_rel_error: float = 1e-3, n_check: int = 2000, seed: int = 0) -> dict:
        """Switch the variance to a low-rank form, ``var(x) = k** - ||W^T k_x||^2``.

        ``W = U_r diag((lambda_r + sigma^2)^-1/2)`` from the top-``r`` eigenpairs of the training kernel ``K``: the
        query kernel ``k_x`` lies almost entirely in that eigenspace for a smooth SE kernel, so the dropped
        terms are tiny. ``r`` is the smallest power-of-two multiple of 8 (per output, then the largest) whose
        largest relative error against the exact variance is below ``max_rel_error`` on the training inputs
        and ``n_check`` points uniform in their bounding box. Measured on the Furuta GPs (N = 800): rank 100
        gives <= 7e-5 relative error on the whole 2145-point data pool, for 8x fewer variance flops.

        Returns ``{"rank", "max_rel_error"}`` as measured.
        """
        with torch.no_grad():
            self.var_basis = None
            self._constants.clear()  # built with the old (or no) basis
            K = self.train_kernel()
            if self.sample_noise is None:
                lam, U = torch.linalg.eigh(K)  # ascending
                shift, rows = self.noise.reshape(-1, 1), None
            else:
                # K + D = D^1/2 (D^-1/2 K D^-1/2 + I) D^1/2: the whitened kernel's eigenpairs,
                # W = D^-1/2 U (lam + 1)^-1/2
                rows = self.sample_noise.rsqrt()
                lam, U = torch.linalg.eigh(rows.unsqueeze(-1) * K * rows.unsqueeze(-2))
                shift = torch.ones_like(self.noise).reshape(-1, 1)
            lam, U = lam.flip(-1), U.flip(-1)
            _, k, _ = self._kernel(self._check_points(n_check, seed))
            exact = self._variance(k, include_noise=False)
            N, rank, err = lam.shape[-1], 8, float("inf")
            while True:
                W = U[..., :rank] / torch.sqrt(lam[..., :rank].clamp_min(0) + shift).unsqueeze(-2)
                if rows is not None:
                    W = rows.unsqueeze(-1) * W
                approx = (self.outputscale.unsqueeze(-1) - (k @ W).pow(2).sum(-1)).clamp_min(0.0)
                err = float(((approx - exact).abs() / exact.clamp_min(1e-300)).max())
                if err <= max_rel_error or rank >= N:
                    break
                rank = min(N, rank * 2)
            self.var_basis = W.contiguous()
        return {"rank": int(rank), "max_rel_error": err}

    def train_kernel(self) -> Tensor:
        """``p x N x N`` kernel ``K`` of the training inputs (standardised units, without the noise)."""
        return se_train_kernel(self.train_scaled, self.train_sq, self.outputscale)

    def train_inputs_raw(self) -> Tensor:
        """``N x d`` training inputs in raw units (query order)."""
        return self.train_scaled[0] / self.query_scale[0] + self.x_mean

    def _out(self, t: Tensor, batch: torch.Size) -> Tensor:
        return t.mT.reshape(*batch, self.num_outputs)

    def mean(self, x: Tensor) -> Tensor:
        """Posterior mean (7a). ``... x d`` raw queries -> ``... x p`` raw outputs."""
        return self._query(x, want_jac=False, want_var=False)[0]

    def forward(self, x: Tensor, include_noise: bool = False) -> tuple[Tensor, Tensor]:
        """Posterior mean and variance (7a)-(7b).

        Args:
            x: ``... x d`` raw queries, columns in ``input_names`` order.
            include_noise: add the observation noise sigma^2 to the latent variance.

        Returns:
            ``(mean, var)``, each ``... x p`` in raw output units.
        """
        mean, _, var = self._query(x, want_jac=False, want_var=True, include_noise=include_noise)
        return mean, var

    predict = forward

    def predict_with_jacobian(self, x: Tensor, include_noise: bool = False) -> tuple[Tensor, Tensor, Tensor]:
        """Mean, variance and the mean's Jacobian in closed form.

        Args:
            x: ``... x d`` raw queries.
            include_noise: add sigma^2 to the variance.

        Returns:
            ``(mean ... x p, var ... x p, jac ... x p x d)`` with ``jac[..., j, i] = d mean_j / d x_i``.
        """
        mean, jac, var = self._query(x, want_jac=True, want_var=True, include_noise=include_noise)
        return mean, var, jac

    def variance_and_gradient(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Latent variance (7b) ``... x p`` (raw units, clamped at 0) and its gradient in the query
        ``... x p x d``, in closed form and without a graph.

        With ``k_j = s_f exp(-|s - X_j|^2 / 2)`` in scaled units, ``var = s_f - k^T c`` where ``c = (K + s^2 I)^-1 k``
        (or ``W W^T k`` for the low-rank variance), so ``d var / ds = 2 sum_j c_j k_j (s - X_j)``; zero where the
        variance is clamped.
        """
        with torch.no_grad():
            s, batch = self._scaled(x)
            k = se_kernel(s, self.train_scaled, self.train_sq, self.outputscale)  # p x Q x N
            if self.var_basis is not None:
                u = k @ self.var_basis
                ck = (u @ self.var_basis.mT) * k
                latent = self.outputscale.unsqueeze(-1) - u.pow(2).sum(-1)
            else:
                ck = torch.cholesky_solve(k.mT, self.chol).mT * k
                latent = self.outputscale.unsqueeze(-1) - ck.sum(-1)
            g = 2.0 * (s * ck.sum(-1, keepdim=True) - ck @ self.train_scaled)  # p x Q x d, d latent / ds
            scale2 = self.y_std.pow(2)
            g = g * ((latent > 0).to(g.dtype) * scale2.unsqueeze(-1)).unsqueeze(-1) * self.query_scale.unsqueeze(1)
            var = self._out(self._latent_to_var(latent, include_noise=False), batch) * scale2
            return var, g.transpose(0, 1).reshape(*batch, self.num_outputs, self.num_inputs)

    def mean_and_jacobian(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Mean ``... x p`` and its Jacobian ``... x p x d`` (raw units), without the variance."""
        mean, jac, _ = self._query(x, want_jac=True, want_var=False)
        return mean, jac

    def extra_repr(self) -> str:
        return f"inputs={self.input_names}, outputs={self.output_names}, N={self.alpha.shape[-1]}"
