"""The dynamic mask: Doppler consistency with ego motion, optical-flow consistency, clusters.

A static point's measured radial velocity is ``v_r = -(d̂ · v_radar)`` (+ = receding, as in
the simulator and docs/simulator.md), ``d̂`` its unit direction and ``v_radar`` the radar's own
velocity in its frame. A point whose ``v_r`` departs from that by more than a robust threshold
(k·1.4826·MAD of the frame's residuals about zero, between a floor and a cap) is a dynamic
candidate.
"""

from __future__ import annotations

import numpy as np


def doppler_residual(xyz: np.ndarray, v_r: np.ndarray, v_radar: np.ndarray) -> np.ndarray:
    """(N,) measured minus ego-predicted radial velocity (m/s)."""
    rng = np.linalg.norm(xyz, axis=1)
    d = xyz / np.maximum(rng, 1e-6)[:, None]
    return v_r - (-(d @ v_radar))


def robust_threshold(residual: np.ndarray, k: float, floor: float, cap: float) -> float:
    """``k · 1.4826 · median|residual|``, clipped to ``[floor, cap]``.

    The spread is taken about zero (a static point's residual is zero when the trajectory is
    right) and capped, because a frame filled by one near mover (more than half its points)
    would otherwise raise the threshold above that mover's own residual.
    """
    r = residual[np.isfinite(residual)]
    if r.size == 0:
        return floor
    spread = k * 1.4826 * float(np.median(np.abs(r)))
    return float(np.clip(spread, floor, max(cap, floor)))


def radius_clusters(xyz: np.ndarray, radius: float) -> np.ndarray:
    """(N,) cluster label of each point: connected components of the ``radius`` graph."""
    n = len(xyz)
    labels = np.full(n, -1, np.int64)
    if n == 0:
        return labels
    near = np.linalg.norm(xyz[:, None, :] - xyz[None, :, :], axis=-1) <= radius  # (N, N)
    current = 0
    for seed in range(n):
        if labels[seed] >= 0:
            continue
        frontier = [seed]
        labels[seed] = current
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(near[i] & (labels < 0)):
                labels[j] = current
                frontier.append(int(j))
        current += 1
    return labels


def confirm(candidate: np.ndarray, xyz: np.ndarray, radius: float, min_points: int) -> np.ndarray:
    """(N,) candidates that sit in a cluster of at least ``min_points`` candidates."""
    out = np.zeros(len(xyz), bool)
    idx = np.flatnonzero(candidate)
    if idx.size == 0:
        return out
    labels = radius_clusters(xyz[idx], radius)
    sizes = np.bincount(labels)
    out[idx] = sizes[labels] >= min_points
    return out
