"""Batch-independent exact GP: one SE-kernel GP per output dimension (paper Section II-C, (7)).

The paper models each output dimension f_i with its own GP and treats them as independent. GPyTorch does
that natively with ``batch_shape = [p]``: kernel, outputscale and noise each get a leading batch
dimension and one call trains or evaluates all ``p`` GPs at once. The model works in *standardised*
units (see :mod:`gpbal.gp.transforms`); :class:`gpbal.gp.trained.TrainedGP` maps to and from raw units.
"""

from __future__ import annotations

import gpytorch
import torch
from torch import Tensor

__all__ = ["BatchIndependentGP", "build_model"]


class BatchIndependentGP(gpytorch.models.ExactGP):
    """``p`` independent exact GPs with zero mean and ``ScaleKernel(RBFKernel(ard_num_dims=d))``.

    Args:
        train_x: ``N x d`` standardised inputs (shared by every output).
        train_y: ``N x p`` standardised targets.
        likelihood: a ``GaussianLikelihood`` with ``batch_shape = [p]``.
    """

    def __init__(self, train_x: Tensor, train_y: Tensor, likelihood: gpytorch.likelihoods.GaussianLikelihood):
        p, d = train_y.shape[-1], train_x.shape[-1]
        batch = torch.Size([p])
        # ExactGP with batch_shape [p] expects p x N x d inputs and p x N targets.
        super().__init__(train_x.expand(p, *train_x.shape), train_y.mT.contiguous(), likelihood)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=d, batch_shape=batch), batch_shape=batch
        )
        self.num_outputs = p
        self.num_inputs = d

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        """Prior at ``p x Q x d`` inputs: a batch (``p``) of ``Q``-dimensional Gaussians."""
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    # ---------------------------------------------------------------- hyper-parameters (standardised)
    @property
    def lengthscale(self) -> Tensor:
        """``p x d`` ARD lengthscales (standardised input units)."""
        return self.covar_module.base_kernel.lengthscale.reshape(self.num_outputs, self.num_inputs)

    @property
    def outputscale(self) -> Tensor:
        """``p`` signal variances sigma_f^2 (standardised output units)."""
        return self.covar_module.outputscale.reshape(self.num_outputs)

    @property
    def noise(self) -> Tensor:
        """``p`` noise variances sigma^2 (standardised output units)."""
        return self.likelihood.noise.reshape(self.num_outputs)


def build_model(
    train_x: Tensor,
    train_y: Tensor,
    *,
    noise_lower_bound: float = 1e-6,
    init_lengthscale: float | None = None,
    init_outputscale: float = 1.0,
    init_noise: float = 0.05,
) -> BatchIndependentGP:
    """Construct a :class:`BatchIndependentGP` with its likelihood and initial hyper-parameters.

    Initial values are in standardised units: targets have unit variance, so ``outputscale = 1`` and a
    noise of a few percent of it are neutral starting points. The default lengthscale is 1 (one standard
    deviation of each input). Measured (d = 5, N = 200, 3 seeds, L-BFGS): starting at ``sqrt(d)`` sent
    L-BFGS into the "all noise" optimum on a wiggly target every time (held-out R^2 0.50 against 0.97),
    while 1 and 0.5 reached the same, better optimum as Adam followed by L-BFGS.

    Args:
        train_x: ``N x d`` standardised inputs.
        train_y: ``N x p`` standardised targets.
        noise_lower_bound: ``GreaterThan`` bound on the noise variance (keeps ``K + sigma^2 I`` invertible).
        init_lengthscale: initial ARD lengthscale for every input (default 1).
        init_outputscale: initial signal variance.
        init_noise: initial noise variance; must exceed ``noise_lower_bound``.

    Returns:
        The model (float64 if the data are), its ``likelihood`` attribute set.
    """
    if train_x.ndim != 2 or train_y.ndim != 2 or train_x.shape[0] != train_y.shape[0]:
        raise ValueError(
            "build_model expects N x d inputs and N x p targets, "
            f"got {tuple(train_x.shape)} and {tuple(train_y.shape)}"
        )
    if init_noise <= noise_lower_bound:
        raise ValueError(f"init_noise={init_noise} must exceed noise_lower_bound={noise_lower_bound}")
    p, d = train_y.shape[1], train_x.shape[1]
    batch = torch.Size([p])
    likelihood = gpytorch.likelihoods.GaussianLikelihood(
        batch_shape=batch, noise_constraint=gpytorch.constraints.GreaterThan(noise_lower_bound)
    )
    model = BatchIndependentGP(train_x, train_y, likelihood).to(train_x.dtype)
    ls = 1.0 if init_lengthscale is None else float(init_lengthscale)
    model.covar_module.base_kernel.lengthscale = torch.full((p, 1, d), ls, dtype=train_x.dtype)
    model.covar_module.outputscale = torch.full((p,), float(init_outputscale), dtype=train_x.dtype)
    likelihood.noise = torch.full((p, 1), float(init_noise), dtype=train_x.dtype)
    return model
