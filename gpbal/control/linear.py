"""The linear pieces of the MPC: the double integrators (26) and the discrete algebraic Riccati equation that
gives the terminal weight (Lemma 3)."""

from __future__ import annotations

import numpy as np
import scipy.linalg
import torch
from torch import Tensor


def double_integrator(k: int, dt: float) -> tuple[Tensor, Tensor]:
    """``F_k`` (``2k x 2k``) and ``G_k`` (``2k x k``) of (26)."""
    eye = torch.eye(k, dtype=torch.float64)
    F = torch.block_diag(eye, eye)
    F[:k, k:] = dt * eye
    G = torch.cat([torch.zeros(k, k, dtype=torch.float64), dt * eye])
    return F, G


def solve_dare(A: Tensor, B: Tensor, Q: Tensor, R: Tensor) -> Tensor:
    """Stabilising solution of ``P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA`` (scipy's Schur-method solver).

    Args:
        A: ``s x s``, B: ``s x c``, Q: ``s x s`` (PSD), R: ``c x c`` (PD); ``(A, B)`` stabilisable.

    Returns:
        ``s x s`` symmetric ``P`` (float64).

    Raises:
        RuntimeError: no stabilising solution (``(A, B)`` not stabilisable, or ``(A, Q)`` with unobservable
            unit-circle modes).
    """
    a, b, q, r = (np.asarray(t.detach().cpu(), dtype=np.float64) for t in (A, B, Q, R))
    try:
        P = scipy.linalg.solve_discrete_are(a, b, q, r)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise RuntimeError(f"solve_dare found no stabilising solution ({err}); is (A, B) stabilisable?") from err
    P = torch.as_tensor(P, dtype=torch.float64)
    return 0.5 * (P + P.T)
