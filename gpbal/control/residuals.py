"""Linearised residual blocks: a block's residual ``r`` and Jacobian ``J = dr / d dec`` on the linearised rollout,
in the structure that makes ``J^T W r`` and ``J^T W J`` cheap, and the one assembly that sums them.

A term of the cost (33) that is a weighted sum of squares ``r^T W r`` contributes ``2 J^T W r`` to the gradient and
``2 J^T W J`` to the Gauss-Newton matrix. How those products are formed depends only on the structure of ``J``
and ``W``, never on which term it is, so each structure is one class here and every block (the paper's,
:mod:`gpbal.control.cost_terms`, and those added from outside, :mod:`gpbal.control.blocks`) hands one of them to
:func:`assemble`:

- :class:`Whitened`: ``W^{1/2}`` already applied to ``r`` and ``J`` (a diagonal weight; Theseus' weighted
  residual), any ``J``;
- :class:`Weighted`: a full ``W`` (the terminal weight) or a scalar one, dense ``J``;
- :class:`Constant`: ``J`` and ``W`` do not depend on the decisions (the balance profile (25b) is linear, the
  decisions' own Jacobian is the identity): ``J^T W J`` is built once per horizon and cached by the problem, the
  blocks' matrices summed into one;
- :class:`MaskedRows`: a soft bound on rows of a constant ``J``: the active rows' outer products, from a table;
- :class:`MaskedIdentity`: a soft bound on the decisions themselves;
- :class:`RowSubset`: a dense ``J`` on the problems where the term is active only (``index_add``);
- :class:`GradientOnly`: a term that is not a sum of squares (``nu ||Sigma_alpha||``): its exact gradient, no
  matrix.

Shapes: ``B`` problems, ``D = (H+1) m`` decisions. Each structure's products are written once, fused as the
operation count of a small batch needs (the count is what a B = 1 solve costs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor


class Linearised:
    """A block on the linearised rollout: ``gradient()`` is ``J^T W r`` (``B x D``) and ``gram()`` is ``J^T W J``
    (``B x D x D``, or ``D x D`` for every problem); ``add_*`` add them to the running sums in place (the
    ``B x D x D`` matrix is accumulated in place: at B = 1024 each fresh one is a 25 MB pass)."""

    def gradient(self) -> Tensor:
        raise NotImplementedError

    def gram(self) -> Tensor:
        raise NotImplementedError

    def add_gradient(self, grad: Tensor) -> Tensor:
        grad += self.gradient()
        return grad

    def add_gram(self, acc: Tensor) -> Tensor:
        return acc.add_(self.gram())


@dataclass
class Whitened(Linearised):
    """``r`` (``B x k``) and ``J`` (``B x k x D``) with the diagonal weight's square root applied to both."""

    r: Tensor
    J: Tensor

    def gradient(self) -> Tensor:
        return (self.r.unsqueeze(1) @ self.J).squeeze(1)  # J^T r as r^T J: J read in its own layout

    def gram(self) -> Tensor:
        return torch.einsum("bkd,bke->bde", self.J, self.J)  # 1.6x faster than J^T @ J at B = 1024


@dataclass
class Weighted(Linearised):
    """``r`` (``B x k``), ``J`` (``B x k x D``) and ``W``: a symmetric ``k x k`` matrix or a scalar."""

    r: Tensor
    J: Tensor
    W: Tensor | float

    def gradient(self) -> Tensor:
        if isinstance(self.W, Tensor):
            return (self.J.mT @ (self.r @ self.W).unsqueeze(-1)).squeeze(-1)
        return self.W * (self.J.mT @ self.r.unsqueeze(-1)).squeeze(-1)

    def add_gradient(self, grad: Tensor) -> Tensor:
        if isinstance(self.W, Tensor):
            return super().add_gradient(grad)
        return grad.add_((self.J.mT @ self.r.unsqueeze(-1)).squeeze(-1), alpha=self.W)

    def gram(self) -> Tensor:
        return self.add_gram(self.J.new_zeros(self.J.shape[0], self.J.shape[-1], self.J.shape[-1]))

    def add_gram(self, acc: Tensor) -> Tensor:
        if isinstance(self.W, Tensor):
            return acc.baddbmm_(self.J.mT @ self.W, self.J)
        return acc.baddbmm_(self.J.mT, self.J, alpha=self.W)


@dataclass
class Constant(Linearised):
    """A decision-independent ``J`` and ``W``: ``grad_map`` gives ``J^T W r`` from ``r`` (a cached product), and
    ``constant_gram`` the ``D x D`` matrix; ``key`` names it in the problem's cache."""

    r: Tensor
    grad_map: Callable[[Tensor], Tensor]
    constant_gram: Callable[[], Tensor]
    key: object

    def gradient(self) -> Tensor:
        return self.grad_map(self.r)

    def gram(self) -> Tensor:
        return self.constant_gram()


@dataclass
class MaskedRows(Linearised):
    """A soft bound on rows of a constant Jacobian ``S`` (``T x k x D``): the signed excess ``r`` (``B x T x k``,
    0 where inactive), ``active`` its mask, ``outer`` the table of the rows' outer products (``T k x D^2``) and
    ``weight``."""

    r: Tensor
    active: Tensor
    S: Tensor
    outer: Tensor
    weight: float

    def gradient(self) -> Tensor:
        return self.weight * torch.einsum("tid,bti->bd", self.S, self.r)

    def gram(self) -> Tensor:
        B, D = self.r.shape[0], self.S.shape[-1]
        return self.weight * (self.active.to(self.r.dtype).reshape(B, -1) @ self.outer).view(B, D, D)

    def add_gram(self, acc: Tensor) -> Tensor:
        B, D = acc.shape[:2]
        return acc.add_((self.active.to(self.r.dtype).reshape(B, -1) @ self.outer).view(B, D, D), alpha=self.weight)


@dataclass
class MaskedIdentity(Linearised):
    """A soft bound on the decisions: the signed excess ``r`` (``B x D``, 0 where inactive) and ``weight``."""

    r: Tensor
    weight: float

    def gradient(self) -> Tensor:
        return self.weight * self.r

    def gram(self) -> Tensor:
        return torch.diag_embed(self.weight * (self.r != 0).to(self.r.dtype))

    def add_gram(self, acc: Tensor) -> Tensor:
        acc.diagonal(dim1=-2, dim2=-1).add_((self.r != 0).to(self.r.dtype), alpha=self.weight)
        return acc


@dataclass
class RowSubset(Linearised):
    """A term active on the problems ``rows`` (``B'``) only: ``r`` (``B' x T x k``), ``J`` (``B' x T x k x D``,
    zero where inactive), ``weight``; ``B`` the batch its sums are added into."""

    rows: Tensor
    r: Tensor
    J: Tensor
    weight: float

    B: int

    def gradient(self) -> Tensor:
        return self.add_gradient(self.r.new_zeros(self.B, self.J.shape[-1]))

    def gram(self) -> Tensor:
        D = self.J.shape[-1]
        return self.add_gram(self.r.new_zeros(self.B, D, D))

    def add_gradient(self, grad: Tensor) -> Tensor:
        return grad.index_add_(0, self.rows, torch.einsum("btid,bti->bd", self.J, self.r), alpha=self.weight)

    def add_gram(self, acc: Tensor) -> Tensor:
        J = self.J.reshape(self.rows.numel(), -1, self.J.shape[-1])
        return acc.index_add_(0, self.rows, J.mT @ J, alpha=self.weight)


@dataclass
class GradientOnly:
    """A term with an exact gradient but no Gauss-Newton matrix: ``grad`` on the decisions ``cols`` (a slice), and
    the term's ``value`` (``B``) where the pass that gave the gradient gave it too."""

    grad: Tensor
    cols: slice
    value: Tensor | None = None


Group = Sequence[Linearised]


def assemble(gram_groups: Sequence[Group], grad_groups: Sequence[Group], gradient_only: Sequence[GradientOnly],
             B: int, D: int, dtype: torch.dtype, constant_gram: Callable[[Sequence[Constant]], Tensor],
             with_gradient: bool = True) -> tuple[Tensor | None, Tensor]:
    """The gradient ``2 sum J^T W r`` (plus the gradient-only terms') and the Gauss-Newton matrix ``2 sum J^T W J``.

    The terms come in groups, summed group by group in the given order: a group's own pieces are added together
    first, then to the running sum. The order is part of the result: one Gauss-Newton step turns a difference in
    the last bit of the gradient into ~1e-9 in the next state (a reordered sum moved the Furuta's 30-step closed
    loop by 2.3e-9 and its MPC cost by 4e-6), so the problem fixes it. A group of :class:`Constant` terms enters
    the matrix as one decision-independent matrix, ``constant_gram(group)`` (the problem's cached sum).

    Returns:
        ``(gradient B x D or None, matrix B x D x D)``.
    """
    Hm = None
    for group in gram_groups:
        if all(isinstance(t, Constant) for t in group):
            piece = constant_gram(group)
            Hm = piece.expand(B, D, D).clone() if Hm is None else Hm.add_(piece)
            continue
        for t in group:
            Hm = t.gram() if Hm is None else t.add_gram(Hm)
    if Hm is None:
        Hm = torch.zeros(B, D, D, dtype=dtype)
    Hm.mul_(2.0)
    if not with_gradient:
        return None, Hm
    grad = None
    for group in grad_groups:
        if len(group) == 1:
            grad = group[0].gradient() if grad is None else group[0].add_gradient(grad)
            continue
        piece = group[0].gradient()
        for t in group[1:]:
            piece = piece + t.gradient()
        grad = piece if grad is None else grad.add_(piece)
    grad = 2.0 * grad if grad is not None else torch.zeros(B, D, dtype=dtype)
    for t in gradient_only:
        grad[:, t.cols] += t.grad
    return grad, Hm
