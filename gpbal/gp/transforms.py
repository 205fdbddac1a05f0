"""Per-column standardisation of GP inputs and outputs.

The GP hyper-parameters are initialised and bounded in standardised units (unit variance per column), so
the same initial lengthscale and noise floor make sense for a Furuta angle in radians and a bikebot
position in metres. The transform travels with the model (buffers, hence in every ``state_dict``) so a
checkpoint can never be paired with the wrong scaling.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["Standardizer"]


class Standardizer(nn.Module):
    """Affine map ``z = (x - mean) / std`` applied column-wise over the last dimension.

    Attributes:
        mean: ``d`` column means (float64 buffer).
        std: ``d`` column standard deviations (float64 buffer); columns with (near) zero spread get
            ``std = 1`` so a constant input does not produce a division by zero.
    """

    mean: Tensor
    std: Tensor

    def __init__(self, dim: int, dtype: torch.dtype = torch.float64) -> None:
        """Create an identity transform of ``dim`` columns (call :meth:`fit` or load a state dict).

        Args:
            dim: number of columns.
            dtype: dtype of the stored statistics.
        """
        super().__init__()
        if not isinstance(dim, int) or dim < 1:
            raise ValueError(f"Standardizer dim must be a positive int, got {dim!r}")
        self.register_buffer("mean", torch.zeros(dim, dtype=dtype))
        self.register_buffer("std", torch.ones(dim, dtype=dtype))

    @classmethod
    def from_data(cls, data: Tensor, min_std: float = 1e-12) -> Standardizer:
        """Fit the transform to ``data``.

        Args:
            data: ``N x d`` samples.
            min_std: spreads below this are replaced by 1 (constant column).

        Returns:
            A fitted :class:`Standardizer` in ``data``'s dtype.
        """
        if data.ndim != 2 or data.shape[0] < 1:
            raise ValueError(
                f"Standardizer.from_data expects N x d data with N >= 1, got shape {tuple(data.shape)}"
            )
        out = cls(data.shape[1], dtype=data.dtype)
        mean = data.mean(dim=0)
        # Population std (unbiased=False) so N = 1 still gives a finite value.
        std = data.std(dim=0, unbiased=False)
        std = torch.where(std > min_std, std, torch.ones_like(std))
        out.mean.copy_(mean.detach())
        out.std.copy_(std.detach())
        return out

    @property
    def dim(self) -> int:
        """Number of columns ``d``."""
        return int(self.mean.shape[0])

    def forward(self, x: Tensor) -> Tensor:
        """Standardise: ``... x d`` raw -> ``... x d`` standardised."""
        self._check(x)
        return (x - self.mean) / self.std

    def inverse(self, z: Tensor) -> Tensor:
        """Undo :meth:`forward`: ``... x d`` standardised -> ``... x d`` raw."""
        self._check(z)
        return z * self.std + self.mean

    def jacobian_scale(self) -> Tensor:
        """Diagonal of ``dz/dx`` (= ``1 / std``), shape ``d``; the inverse map's Jacobian is ``std``."""
        return 1.0 / self.std

    def _check(self, x: Tensor) -> None:
        if x.shape[-1] != self.dim:
            raise ValueError(f"Standardizer expects last dimension {self.dim}, got shape {tuple(x.shape)}")

    def extra_repr(self) -> str:
        return f"dim={self.dim}"
