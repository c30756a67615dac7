"""Distances between two 1-D samples and nearest-neighbour distances between point sets.

Both sample distances compare the empirical distributions: the 1-D Wasserstein distance is the
area between the two empirical CDFs (in the quantity's unit), the two-sample Kolmogorov-Smirnov
statistic their largest vertical gap (0..1). Written here (numpy only) because scipy is not a
dependency of the project.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
NN_BLOCK = 512  # rows of the distance matrix computed at once


def _ecdfs(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    a, b = np.sort(np.asarray(a, np.float64)), np.sort(np.asarray(b, np.float64))
    if len(a) == 0 or len(b) == 0:
        raise ValueError("both samples need at least one value")
    grid = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(a, grid, side="right") / len(a)
    fb = np.searchsorted(b, grid, side="right") / len(b)
    return grid, fa, fb


def wasserstein_1d(a: FloatArray, b: FloatArray) -> float:
    """``∫ |F_a(x) - F_b(x)| dx``: the earth mover's distance of two 1-D samples."""
    grid, fa, fb = _ecdfs(a, b)
    return float(np.sum(np.abs(fa - fb)[:-1] * np.diff(grid)))


def ks_statistic(a: FloatArray, b: FloatArray) -> float:
    """``sup |F_a(x) - F_b(x)|``: the two-sample Kolmogorov-Smirnov statistic."""
    _, fa, fb = _ecdfs(a, b)
    return float(np.max(np.abs(fa - fb)))


def nearest_distances(
    query: FloatArray, points: FloatArray, exclude_self: bool = False
) -> FloatArray:
    """Distance from each ``query`` row to its nearest row of ``points`` (brute force, blocked).

    ``exclude_self`` skips the zero distance of a point to itself (``query is points``).
    Empty ``points`` (or a single point with ``exclude_self``) gives ``inf``.
    """
    q = np.asarray(query, np.float64)
    p = np.asarray(points, np.float64)
    out = np.full(len(q), np.inf)
    if len(p) == 0:
        return out
    for lo in range(0, len(q), NN_BLOCK):
        d2 = np.sum((q[lo : lo + NN_BLOCK, None, :] - p[None, :, :]) ** 2, axis=-1)
        if exclude_self:
            rows = np.arange(lo, min(lo + NN_BLOCK, len(q)))
            d2[rows - lo, rows] = np.inf
        out[lo : lo + NN_BLOCK] = np.sqrt(d2.min(axis=1))
    return out
