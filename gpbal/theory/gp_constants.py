"""GP constants of the analysis: Lemma 1's beta (with the information gain and an RKHS-norm estimate),
sigma_max, and Lipschitz constants of the posterior mean.

Estimators (each an estimate from the GP and its data, not a certificate):

- information gain ``gamma``: Lemma 1 uses the *maximum* over all input sets of size N of
  ``1/2 log det(I + sigma^-2 K_X)``; we evaluate it at the training inputs, which is a lower bound of that
  maximum (and the quantity the GP actually conditions on).
- ``||f||_k``: the RKHS norm of the posterior mean, ``sqrt(a^T K a)`` with ``a = (K + sigma^2 I)^-1 y`` (standardised
  units; the norm is invariant to the output scaling because the kernel scales with it).
- ``beta = sqrt(2 ||f||_k^2 + 300 gamma ln^3((N + 1) / delta))`` (Lemma 1, [36, Th. 6]).
- a practical ``beta`` (Fiedler, Scherer & Trimpe 2021, "Practical and rigorous uncertainty bounds for Gaussian
  process regression", Th. 1 after Chowdhury & Gopalan 2017, with ``lambda = sigma^2 < 1`` in standardised units so
  ``lambda_bar = 1``): ``beta = B + (R / sigma) sqrt(ln det(I + sigma^-2 K_X) - 2 ln delta)`` with the noise's
  sub-Gaussian constant ``R`` taken as the fitted noise std (``R / sigma = 1``) and ``B`` the RKHS-norm estimate
  above times ``rkhs_factor``. It is a certificate only if ``B`` bounds the true function's norm; the posterior
  mean's norm is an under-estimate of it, hence the factor and the measured coverage beside it.
- ``sigma_max^2 = max_j (sigma_f,j^2 + sigma_j^2)`` in raw output units ((28) and Lemma 4).
- Lipschitz constants: the largest spectral norm of the relevant block of the mean's Jacobian over the
  training inputs and ``n_samples`` points drawn uniformly in their bounding box.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.gp.predictor import GPPredictor


def _train_kernel(gp: GPPredictor) -> tuple[Tensor, Tensor]:
    """Per output ``p x N x N`` kernel ``K`` (standardised) and ``p`` noise variances."""
    return gp.train_kernel(), gp.noise


def information_gain(gp: GPPredictor) -> Tensor:
    """``p`` values of ``1/2 log det(I + sigma^-2 K_X)`` at the training inputs (``1/2 log det(I + D^-1/2 K_X
    D^-1/2)`` when the samples have their own noise variances ``D``, ``gp.sample_noise``)."""
    K, noise = _train_kernel(gp)
    eye = torch.eye(K.shape[-1], dtype=K.dtype)
    if gp.sample_noise is not None:
        rows = gp.sample_noise.rsqrt()
        return 0.5 * torch.logdet(eye + rows.unsqueeze(-1) * K * rows.unsqueeze(-2))
    return 0.5 * torch.logdet(eye + K / noise.reshape(-1, 1, 1))


def rkhs_norm(gp: GPPredictor) -> Tensor:
    """``p`` RKHS norms of the posterior means, ``sqrt(a^T K a)``."""
    K, _ = _train_kernel(gp)
    a = gp.alpha.unsqueeze(-1)
    return (a.mT @ K @ a).reshape(-1).clamp_min(0.0).sqrt()


def lemma1_beta(gp: GPPredictor, delta: float) -> Tensor:
    """``p`` values of Lemma 1's ``beta`` for confidence ``1 - delta`` per output."""
    if not 0 < delta < 1:
        raise ValueError(f"delta must be in (0, 1), got {delta}")
    n = gp.alpha.shape[-1]
    return torch.sqrt(2 * rkhs_norm(gp) ** 2 + 300 * information_gain(gp) * math.log((n + 1) / delta) ** 3)


def practical_beta(gp: GPPredictor, delta: float, rkhs_factor: float = 1.0) -> Tensor:
    """``p`` values of Fiedler et al.'s ``beta`` (module docstring) for confidence ``1 - delta`` per output."""
    if not 0 < delta < 1:
        raise ValueError(f"delta must be in (0, 1), got {delta}")
    return rkhs_factor * rkhs_norm(gp) + torch.sqrt(2 * information_gain(gp) - 2 * math.log(delta))


def sigma_max_sq(gp: GPPredictor) -> float:
    """``max_j (sigma_f,j^2 + sigma_j^2)`` in raw output units."""
    return float(((gp.outputscale + gp.noise) * gp.y_std**2).max())


def raw_training_inputs(gp: GPPredictor) -> Tensor:
    """``N x d`` training inputs in raw units (the predictor stores them standardised and scaled)."""
    return gp.train_scaled[0] / gp.query_scale[0] + gp.x_mean


def lipschitz(gp: GPPredictor, columns: list[int], n_samples: int = 2000, seed: int = 0,
              points: Tensor | None = None) -> float:
    """Largest spectral norm of ``d mean / d x[columns]`` (``p x len(columns)``) over the data region.

    Args:
        gp: the GP; columns: input columns (indices into ``gp.input_names``) of the block.
        n_samples: extra points uniform in the training inputs' bounding box.
        points: evaluate at these raw inputs (``Q x d``) instead.
    """
    if not columns:
        return 0.0
    if points is None:
        x = raw_training_inputs(gp)
        g = torch.Generator().manual_seed(seed)
        lo, hi = x.min(0).values, x.max(0).values
        points = torch.cat([x, lo + (hi - lo) * torch.rand(n_samples, x.shape[1], generator=g, dtype=x.dtype)])
    _, jac = gp.mean_and_jacobian(points)
    return float(torch.linalg.matrix_norm(jac[..., columns], ord=2).max())
