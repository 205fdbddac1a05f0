"""Numerical differentiation of logged angles (paper Section VI-B: velocities and accelerations "by numerical
differentiation"), never the plant's true derivatives.

Inputs are held constant over each log period ``[t_k, t_{k+1})`` (zero-order hold), so the acceleration is
only well defined *between* samples. We therefore fit a local polynomial to the ``2w`` samples around the
midpoint ``t_k + h/2`` and evaluate position, velocity and acceleration there, pairing them with ``u_k``, the
input that was actually applied at that instant. This avoids the bias a centred stencil at ``t_k`` gets from
the input jump at ``t_k``.
"""

from __future__ import annotations

import numpy as np


def midpoint_stencil(h: float, half_width: int = 3, degree: int = 3) -> np.ndarray:
    """Least-squares polynomial stencil for value, first and second derivative at a midpoint.

    Args:
        h: sample period (s).
        half_width: ``w``; the stencil uses samples ``k-w+1 .. k+w`` (``2w`` samples).
        degree: polynomial degree (< 2w).

    Returns:
        ``3 x 2w`` matrix ``C``: ``[q, q_dot, q_ddot](t_k + h/2) = C @ q[k-w+1 : k+w+1]``.
    """
    if degree >= 2 * half_width:
        raise ValueError(f"degree {degree} needs more than {2 * half_width} samples")
    offsets = (np.arange(-half_width + 1, half_width + 1) - 0.5) * h
    vander = offsets[:, None] ** np.arange(degree + 1)[None, :]
    coef = np.linalg.pinv(vander)  # (degree+1) x 2w: polynomial coefficients from samples
    return np.stack([coef[0], coef[1], 2.0 * coef[2]])


def differentiate_midpoints(q: np.ndarray, h: float, half_width: int = 3, degree: int = 3) -> np.ndarray:
    """Value, velocity and acceleration of every signal at every interior midpoint.

    Args:
        q: ``T x c`` samples of ``c`` signals at period ``h``.

    Returns:
        ``(T - 2w + 1) x 3 x c``; row ``j`` is at ``t_{j+w-1} + h/2`` (between samples ``j+w-1`` and ``j+w``).
    """
    C = midpoint_stencil(h, half_width, degree)
    T, width = q.shape[0], 2 * half_width
    if T < width:
        return np.zeros((0, 3, q.shape[1]))
    windows = np.lib.stride_tricks.sliding_window_view(q, width, axis=0)  # (T-2w+1) x c x 2w
    return np.einsum("dw,jcw->jdc", C, windows)


def stencil_noise_std(h: float, half_width: int = 3, degree: int = 3, noise_std: float = 1.0) -> np.ndarray:
    """Std of the position, velocity and acceleration the midpoint stencil makes of white position noise.

    The stencil is linear, so white noise of std ``s`` on the samples gives ``s * ||C_d||`` on derivative ``d``.
    This is what a GP label or input differentiated from noisy angles carries on top of the signal: with the
    Furuta pool's encoders (``s`` = 3.1 mrad) and ``w = 3`` at 100 Hz, 10 rad/s^2 on every acceleration.

    Returns:
        ``3``: the std of ``[q, q_dot, q_ddot]`` at the midpoint.
    """
    return noise_std * np.linalg.norm(midpoint_stencil(h, half_width, degree), axis=1)
