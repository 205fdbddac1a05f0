"""Runs that went numerically wrong count as failures, with their reason, never as silent successes.

The engine flags a run that falls over. A run can also break without falling: the MPC returns a non-finite
cost or plan (every later input is then garbage), or the state itself stops being finite. Such a run is
marked failed from the first bad control step, so its metrics cover only the samples before it.
"""

from __future__ import annotations

import numpy as np

from gpbal.sim.engine import Rollout

#: controller diagnostics whose non-finite value means the controller's output is unusable
_CHECKED_INFO = {"mpc_cost": "MPC cost", "w": "MPC plan"}


def _first_bad(bad: np.ndarray) -> np.ndarray:
    """``B`` index of the first True of each ``B x T`` row, ``T`` where there is none."""
    T = bad.shape[1]
    return np.where(bad.any(1), bad.argmax(1), T)


def mark_numerical_failures(ro: Rollout) -> list[str | None]:
    """Mark runs with a non-finite MPC cost / plan, applied input or state as failed (in place).

    Args:
        ro: the rollout; ``failed`` and ``fail_time`` (``B``) are updated for the runs that broke before
            they fell (or without falling).

    Returns:
        ``B`` failure reasons: ``None`` for a run that did not fail, ``"fall"`` for a fall, otherwise e.g.
        ``"non-finite MPC cost at t=0.40 s"``.
    """
    B, T = ro.failed.shape[0], ro.t.size
    checks = {name: ro.info[key] for key, name in _CHECKED_INFO.items() if key in ro.info}
    checks["input"], checks["state"] = ro.u, ro.state
    fall_k = np.where(np.isnan(ro.fail_time), np.inf, ro.fail_time)
    reasons: list[str | None] = ["fall" if f else None for f in ro.failed]
    first = np.full(B, T)
    what = [""] * B
    for name, values in checks.items():
        bad = ~np.isfinite(values.reshape(B, T, -1)).all(-1)
        k = _first_bad(bad)
        for b in np.flatnonzero(k < first):
            first[b], what[b] = k[b], name
    for b in np.flatnonzero(first < T):
        t_bad = float(ro.t[first[b]])
        if t_bad < fall_k[b]:  # broke before (or without) a fall: the breakage is the reason
            ro.failed[b] = True
            ro.fail_time[b] = t_bad
            reasons[b] = f"non-finite {what[b]} at t={t_bad:.2f} s"
    return reasons
