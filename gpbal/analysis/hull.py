"""Convex hull of 2-D error samples: the paper's Fig. 10 contours are "the smallest convex coverage" of the
(||e_theta||, ||e_alpha||) points.

``scipy.spatial.ConvexHull`` (Qhull) when scipy is importable and the points span a plane; Andrew's monotone
chain otherwise (no scipy, fewer than three points, or all points collinear, where Qhull raises).
"""

from __future__ import annotations

import numpy as np


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def monotone_chain(points: np.ndarray) -> np.ndarray:
    """Hull vertices counter-clockwise, starting at the lowest-x (then lowest-y) point, no repeated closing
    vertex, collinear boundary points dropped.

    Args:
        points: ``P x 2``.

    Returns:
        ``V x 2`` (``V <= 2`` for degenerate inputs: one point, or the two ends of a segment).
    """
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(pts) <= 2:
        return pts

    def half(seq: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for p in seq:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        return chain

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Hull vertices of ``P x 2`` finite points, counter-clockwise (``V x 2``; empty ``0 x 2`` if none)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) == 0:
        return np.zeros((0, 2))
    try:
        from scipy.spatial import ConvexHull, QhullError
    except ImportError:
        return monotone_chain(pts)
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):  # < 3 points or no area: the exact fallback handles it
        return monotone_chain(pts)
    return pts[hull.vertices]  # 2-D: Qhull returns them counter-clockwise


def polygon_area(vertices: np.ndarray) -> float:
    """Shoelace area of a simple polygon ``V x 2`` (0 for ``V < 3``): the contour size the figure reports."""
    v = np.asarray(vertices, dtype=float)
    if len(v) < 3:
        return 0.0
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
