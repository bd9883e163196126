"""Footprints on the table: the 2-D convex hull of an object's vertices seen from above, and the test that two
footprints keep a gap between them (separating axes)."""

from __future__ import annotations

import numpy as np


def footprint(points_xy) -> np.ndarray:
    """(K, 2) counter-clockwise vertices of the convex hull of ``points_xy`` (N, 2) [m]."""
    from scipy.spatial import ConvexHull

    p = np.asarray(points_xy, np.float64).reshape(-1, 2)
    try:
        h = ConvexHull(p)
    except Exception:  # collinear or too few points: their bounding box stands in
        lo, hi = p.min(0), p.max(0)
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return p[h.vertices]


def _axes(poly: np.ndarray) -> np.ndarray:
    e = np.roll(poly, -1, axis=0) - poly
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n[ln[:, 0] > 1e-12] / ln[ln[:, 0] > 1e-12]


def separation(a: np.ndarray, b: np.ndarray) -> float:
    """The largest gap [m] between the projections of the convex polygons ``a`` and ``b`` on any edge normal of
    either (negative: they overlap by at least that much along every such axis). A lower bound of their
    Euclidean distance when positive."""
    best = -np.inf
    for n in np.concatenate([_axes(a), _axes(b)]):
        pa, pb = a @ n, b @ n
        best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return float(best)


def footprints_apart(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Whether the convex footprints ``a`` and ``b`` are at least ``gap`` [m] apart (separating-axis test: an axis
    along which their projections keep the gap proves it)."""
    return separation(a, b) >= gap
