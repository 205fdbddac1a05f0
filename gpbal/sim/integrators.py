"""Fixed-step integrators for the plant (zero-order hold on the input over a step)."""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor

Dynamics = Callable[[Tensor, Tensor], Tensor]


def rk4_step(f: Dynamics, s: Tensor, u: Tensor, h: float) -> Tensor:
    """One classical Runge-Kutta step of ``ds/dt = f(s, u)`` with ``u`` held constant.

    Args:
        f: batched dynamics ``(B x S, B x m) -> B x S``.
        s: ``B x S`` state.
        u: ``B x m`` input, held over the step.
        h: step (s).

    Returns:
        ``B x S`` state after ``h``.
    """
    k1 = f(s, u)
    k2 = f(s + 0.5 * h * k1, u)
    k3 = f(s + 0.5 * h * k2, u)
    k4 = f(s + h * k3, u)
    return s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def euler_step(f: Dynamics, s: Tensor, u: Tensor, h: float) -> Tensor:
    """Forward Euler, kept for the convergence-order test; ``B x S`` -> ``B x S``."""
    return s + h * f(s, u)


def integrate(f: Dynamics, s: Tensor, u: Tensor, duration: float, substeps: int, step=rk4_step) -> Tensor:
    """Integrate ``duration`` seconds in ``substeps`` equal steps of ``step`` (``B x S`` -> ``B x S``)."""
    h = duration / substeps
    for _ in range(substeps):
        s = step(f, s, u, h)
    return s
