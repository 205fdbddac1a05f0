"""Products of many small matrices, written for the batch size at hand.

The MPC's linearisation multiplies ``2 x 4``-sized blocks at every horizon step of every problem: one operation
each at B = 1 (where the number of operations is the cost), 28,672 tiny matrices at B = 1024 (where a batched GEMM
pays per matrix and a broadcast operand is materialised first).
"""

from __future__ import annotations

from torch import Tensor

__all__ = ["small_matmul"]


def small_matmul(a: Tensor, b: Tensor) -> Tensor:
    """``a @ b`` for ``... x p x k`` by ``... x k x D`` (batch dimensions broadcast) with a small inner ``k``.

    A small product is one matmul (one operation is what it costs); a large one is ``k`` broadcast multiply-adds:
    a batched GEMM of 28,672 ``1 x 4`` by ``4 x 56`` matrices (the bikebot's horizon at B = 1024) took 2x as long,
    and a broadcast operand of a matmul is materialised first.
    """
    if a.shape[:-2].numel() * a.shape[-2] * b.shape[-1] < 2**16 and b.shape[:-2].numel() * b.shape[-1] < 2**16:
        return a @ b
    out = a[..., 0, None] * b[..., None, 0, :]
    for c in range(1, a.shape[-1]):
        out.addcmul_(a[..., c, None], b[..., None, c, :])
    return out
