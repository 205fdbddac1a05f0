"""small_matmul is the matrix product in both of its regimes (one matmul, broadcast multiply-adds)."""

import pytest
import torch

from gpbal.batched import small_matmul


@pytest.mark.parametrize(("a_shape", "b_shape"), [
    ((3, 5, 1, 4), (3, 5, 4, 56)),  # small: one matmul
    ((1024, 28, 1, 4), (1024, 28, 4, 56)),  # large: broadcast multiply-adds
    ((4, 2), (28, 1024, 2, 8)),  # a constant left factor broadcast over a large batch
    ((28, 1024, 4, 2), (28, 1, 2, 56)),  # a per-step right factor broadcast over the problems
])
def test_small_matmul_is_the_product(a_shape, b_shape):
    g = torch.Generator().manual_seed(0)
    a = torch.randn(*a_shape, generator=g, dtype=torch.float64)
    b = torch.randn(*b_shape, generator=g, dtype=torch.float64)
    torch.testing.assert_close(small_matmul(a, b), a @ b, rtol=1e-12, atol=1e-12)
    # a transposed (non-contiguous) operand, as the sensitivities are passed
    bt = b.transpose(0, 1).contiguous().transpose(0, 1) if b.dim() == 4 else b
    torch.testing.assert_close(small_matmul(a, bt), a @ b, rtol=1e-12, atol=1e-12)
