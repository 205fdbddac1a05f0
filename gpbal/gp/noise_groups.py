"""A second noise level for a group of training samples, by marginal likelihood with the kernel fixed.

Closed-loop samples (:mod:`gpbal.data.closed_loop`) sit beside the open-loop pool with a different noise: on
fig10a the pool's gp_theta labels carry ~16 rad/s^2 (the 60 ms stencil on the encoders, and the falling swings'
large accelerations), the closed-loop ones ~0.2-0.7 (their own longer stencil on a balanced loop). Conditioned on
with the pool's noise, 800 closed-loop samples average down to no better than ``16 / sqrt(800)`` ~ 0.6 rad/s^2
along the path, whatever their quality. One fitted noise level for both collapses the fit instead (the refit of
``data.closed_loop.hypers=refit``). This module keeps the first fit's kernel and noise and picks one factor ``r``
per output on the group's noise variance, ``K + sigma^2 diag(1 | r)``, maximising the log marginal likelihood
over a log grid (a 1-D search, robust to several optima; the factor's step is 0.1 decade).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gpbal.gp.predictor import cholesky_with_jitter
from gpbal.gp.trained import TrainedGP

__all__ = ["FACTORS", "group_noise_scale"]

#: the searched factors on the noise variance, 1e-6 .. 10 in 0.1-decade steps (1 = the pool's level, included)
FACTORS = torch.logspace(-6, 1, 71, dtype=torch.float64)


def _log_likelihood(K: Tensor, y: Tensor, diag: Tensor, name: str) -> float:
    """``log N(y; 0, K + diag(diag))`` for one output (``K`` N x N, ``y``/``diag`` N)."""
    A = K.clone()
    A.diagonal().add_(diag)
    L, _ = cholesky_with_jitter(A, (1e-8, 1e-6), name)
    a = torch.cholesky_solve(y.unsqueeze(-1), L).squeeze(-1)
    return float(-0.5 * (y @ a) - torch.log(torch.diagonal(L)).sum() - 0.5 * y.numel() * math.log(2 * math.pi))


def group_noise_scale(gp: TrainedGP, group: Tensor, factors: Tensor = FACTORS) -> tuple[Tensor, list[dict]]:
    """Per output, the factor on ``gp``'s noise variance for the samples in ``group`` that maximises the likelihood.

    Args:
        gp: a GP with one noise level (its hyper-parameters are kept; e.g. the first fit's, conditioned on the
            union by :func:`~gpbal.training.with_hypers_of`).
        group: ``N`` booleans over ``gp``'s training samples (the closed-loop ones), at least one true and one
            false.
        factors: candidate factors (positive).

    Returns:
        ``noise_scale`` (``p x N``: 1 outside the group, the chosen factor inside) and, per output, ``{"output",
        "factor", "noise_std", "group_noise_std"`` (raw output units), ``"log_lik_gain"`` (per datum, over the
        single level)}``.
    """
    n = gp.train_x.shape[0]
    group = torch.as_tensor(group, dtype=torch.bool)
    if group.shape != (n,) or not bool(group.any()) or bool(group.all()):
        raise ValueError(f"{gp.name}: group must be {n} booleans with both groups present, got shape "
                         f"{tuple(group.shape)} with {int(group.sum())} true")
    if gp.noise_scale is not None:
        raise ValueError(f"{gp.name} already has per-sample noise; give it a GP with one noise level")
    if not bool((factors > 0).all()):
        raise ValueError(f"factors must be > 0, got min {float(factors.min())}")
    pred = gp.predictor()
    K, noise = pred.train_kernel(), pred.noise
    y = gp.model.train_targets.reshape(pred.num_outputs, n)
    scale, info = torch.ones(pred.num_outputs, n, dtype=torch.float64), []
    for j, out in enumerate(gp.output_names):
        base = _log_likelihood(K[j], y[j], noise[j].expand(n), gp.name)
        lls = [_log_likelihood(K[j], y[j], noise[j] * torch.where(group, r, 1.0), gp.name) for r in factors]
        best = int(torch.tensor(lls).argmax())
        r = float(factors[best])
        scale[j, group] = r
        raw = float(noise[j] * pred.y_std[j] ** 2)
        info.append({"output": out, "factor": r, "noise_std": math.sqrt(raw), "group_noise_std": math.sqrt(raw * r),
                     "log_lik_gain": (lls[best] - base) / n})
    return scale, info
