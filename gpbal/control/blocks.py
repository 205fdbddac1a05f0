"""Cost blocks added to the MPC's cost (33) from outside the package: each a weighted residual with its Jacobian.

A block gives a residual ``r`` (``B x k``) of the plan and its Jacobian ``J = dr / d dec`` (``B x k x D``, ``D =
(H+1) m``) from the linearised rollout; the MPC adds ``weight ||r||^2`` to the cost, ``2 weight J^T r`` to the
linearised gradient and ``2 weight J^T J`` to the Gauss-Newton matrix (the assembly every block of the cost goes
through, :mod:`gpbal.control.residuals`), and the autograd path (L-BFGS, the checks) differentiates the same
residual. The paper's own terms are blocks of the same kind in :mod:`gpbal.control.cost_terms`, written with the
structure of their Jacobians (constant, masked, whitened) for speed; a block list that is empty (the default)
costs nothing. Pass blocks as ``MPCSettings(cost_blocks=(MyBlock(weight=...),))`` or in the config as
``controller.mpc.cost_blocks: [{_target_: my.module.MyBlock, weight: 1.0}]``; ``tests/test_extending.py`` adds an
input-rate penalty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:  # read by the settings, which the config schema imports before torch
    from torch import Tensor

__all__ = ["CostBlock", "PlanPath"]


@dataclass
class PlanPath:
    """What a block may read of a plan.

    Attributes:
        dec: ``B x (H+1) x m`` decisions ``[w, u_f]``.
        theta: ``B x (H+2) x 2m`` predicted mean path (27a).
        alpha_d: ``B x (H+2) x 2n`` balance profile (25b).
        ref: ``B x (H+2) x 2m`` reference.
        S_theta: ``(H+2) x B x 2m x D`` sensitivities of ``theta`` to the decisions (the linearised rollout's; only
            when the Jacobian is asked for, else ``None``).
        S_alpha_d: ``(H+2) x 2n x D`` sensitivities of ``alpha_d`` (fixed: (25b) is linear), or ``None``.
    """

    dec: Tensor
    theta: Tensor
    alpha_d: Tensor
    ref: Tensor
    S_theta: Tensor | None = None
    S_alpha_d: Tensor | None = None


@runtime_checkable
class CostBlock(Protocol):
    """``weight ||residual(path)||^2``, with ``jacobian(path)`` its residual's derivative in the flat decisions."""

    weight: float

    def residual(self, path: PlanPath) -> Tensor:
        """``B x k``: differentiable in ``path.dec`` (and through ``theta``, ``alpha_d``) for the autograd path."""
        ...

    def jacobian(self, path: PlanPath) -> Tensor:
        """``B x k x D``: ``d residual / d dec.flatten(1)``, from ``path.S_theta`` and ``path.S_alpha_d`` where the
        residual depends on the states."""
        ...
