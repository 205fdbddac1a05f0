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
    return np.einsum("dw,jcw->jdc", C, _windows(q, width))


def stencil_noise_std(h: float, half_width: int = 3, degree: int = 3, noise_std: float = 1.0) -> np.ndarray:
    """Std of the position, velocity and acceleration the midpoint stencil makes of white position noise.

    The stencil is linear, so white noise of std ``s`` on the samples gives ``s * ||C_d||`` on derivative ``d``.
    This is what a GP label or input differentiated from noisy angles carries on top of the signal: with the
    Furuta pool's encoders (``s`` = 3.1 mrad) and ``w = 3`` at 100 Hz, 10 rad/s^2 on every acceleration.

    Returns:
        ``3``: the std of ``[q, q_dot, q_ddot]`` at the midpoint.
    """
    return noise_std * np.linalg.norm(midpoint_stencil(h, half_width, degree), axis=1)


def _windows(a: np.ndarray, width: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(a, width, axis=0)  # (T-width+1) x c x width


def filtered_midpoints(q: np.ndarray, h: float, half_width: int = 3, degree: int = 3) -> np.ndarray:
    """Position, velocity and acceleration of every signal, all through the *acceleration* stencil's kernel.

    The acceleration row ``C_2`` of :func:`midpoint_stencil` annihilates constants and lines and maps ``t^2/2``
    to 1, so by Taylor's theorem ``C_2 q = int k(s) q''(s) ds`` with a kernel ``k`` of unit mass over the window
    (its Peano kernel): the label is a weighted *average* of the acceleration, not its value at the midpoint.
    Applying ``C_2`` to the second and first antiderivatives of ``q`` gives the same average of ``q`` and of
    ``q'``. Pairs built from these satisfy any linear relation between the signals exactly (e.g. the Furuta's
    pendulum equation near upright, ``theta'' = a alpha + b alpha'' + c alpha'``), where the value-and-slope
    pairs of :func:`differentiate_midpoints` are off by ``a (k * alpha - alpha(t_mid))``: on fig10a's EIC loop
    at ``w = 20`` that is 0.21 rad/s^2 RMS against 0.03 here (``gpbal.analysis.stencil_pairs``).

    The antiderivatives are trapezoidal (their unknown linear parts vanish under ``C_2``), an ``O(h^2)`` error
    on smooth signals.

    Args:
        q: ``T x c`` samples of ``c`` signals at period ``h``.

    Returns:
        ``(T - 2w + 1) x 3 x c`` ``[k * q, k * q', k * q'']`` at the midpoints of :func:`differentiate_midpoints`.
    """
    c2 = midpoint_stencil(h, half_width, degree)[2]
    width = 2 * half_width
    if q.shape[0] < width:
        return np.zeros((0, 3, q.shape[1]))
    q1 = np.concatenate([np.zeros((1, q.shape[1])), np.cumsum(0.5 * h * (q[1:] + q[:-1]), axis=0)])
    q2 = np.concatenate([np.zeros((1, q.shape[1])), np.cumsum(0.5 * h * (q1[1:] + q1[:-1]), axis=0)])
    return np.stack([np.einsum("w,jcw->jc", c2, _windows(a, width)) for a in (q2, q1, q)], axis=1)


def filtered_zoh(u: np.ndarray, h: float, half_width: int = 3, degree: int = 3) -> np.ndarray:
    """The acceleration stencil's kernel average of a zero-order-hold input (:func:`filtered_midpoints`' ``k * u``).

    ``u[k]`` is held over ``[t_k, t_{k+1})``, so its antiderivatives are exact at the samples:
    ``U1(t_{k+1}) = U1(t_k) + h u_k`` and ``U2(t_{k+1}) = U2(t_k) + h U1(t_k) + h^2 u_k / 2``.

    Args:
        u: ``T x c`` held inputs, aligned with the position samples.

    Returns:
        ``(T - 2w + 1) x c``: ``k * u`` at the midpoints of :func:`differentiate_midpoints` (a run's last
        input does not enter: the window ends at its last sample).
    """
    c2 = midpoint_stencil(h, half_width, degree)[2]
    width = 2 * half_width
    if u.shape[0] < width:
        return np.zeros((0, u.shape[1]))
    u1 = np.concatenate([np.zeros((1, u.shape[1])), np.cumsum(h * u[:-1], axis=0)])
    u2 = np.concatenate([np.zeros((1, u.shape[1])), np.cumsum(h * u1[:-1] + 0.5 * h**2 * u[:-1], axis=0)])
    return np.einsum("w,jcw->jc", c2, _windows(u2, width))
