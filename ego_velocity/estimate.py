"""Ego-velocity from one radar scan's Doppler (radial velocity) measurements.

A static point at unit direction ``d`` (radar frame) has radial velocity ``v_r = −dᵀ v_s``,
where ``v_s`` is the radar's own velocity in its frame (``v_r`` positive receding). Three
points fix ``v_s``; RANSAC over the scan keeps the largest set that agrees, which are the
static points — the rest (moving targets, multipath ghosts, clutter) are flagged dynamic.
A least-squares refit on the inliers gives ``v_s`` and its covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ego_velocity.draws import minimal_draws
from ego_velocity.errors import RadarInputError
from shared.geometry import solve_each


@dataclass(frozen=True)
class EgoVelocity:
    """The radar's velocity in its own frame from one scan.

    Attributes:
        v_radar: (3,) m/s.
        covariance: (3, 3) m²/s².
        inliers: (N,) True for the points consistent with a static world.
        residual_std: m/s, spread of the inliers' radial velocities about the fit.
    """

    v_radar: np.ndarray
    covariance: np.ndarray
    inliers: np.ndarray
    residual_std: float

    @property
    def dynamic(self) -> np.ndarray:
        """(N,) True for the points that move (or are not real)."""
        return ~self.inliers


def radial_directions(xyz: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors from the radar to each point (zero rows for points at the origin)."""
    r = np.linalg.norm(xyz, axis=1, keepdims=True)
    return np.divide(xyz, r, out=np.zeros_like(xyz), where=r > 1e-6)


def estimate_ego_velocity(
    points: np.ndarray,
    threshold: float = 0.15,
    min_inliers: int = 8,
    min_inlier_share: float = 0.25,
    iterations: int = 60,
    prior: np.ndarray | None = None,
    prior_radius: float = 1.5,
    irls_steps: int = 0,
    seed: int = 0,
) -> EgoVelocity | None:
    """RANSAC ego-velocity of a scan of (N, ≥4) points ``x, y, z, v_r, ...``.

    Args:
        points: radar points in the radar frame.
        threshold: m/s; a point within this of the model's radial velocity is an inlier.
        min_inliers: fewer static points than this give None.
        min_inlier_share: so do fewer than this share of the scan.
        iterations: RANSAC draws.
        prior: an expected ``v_s`` (neighbouring scans, the IMU); only hypotheses within
            ``prior_radius`` m/s of it are considered, which keeps RANSAC off a large moving
            object that fills most of the scan.
        prior_radius: m/s.
        irls_steps: after the inlier refit, this many iteratively reweighted least-squares
            steps with Cauchy weights (scale ``threshold``) over the points within three
            thresholds, which softens the hard inlier cut.
        seed: seeds the draws, so the same scan gives the same answer.

    Returns:
        The estimate, or None when the scan does not determine it.

    Raises:
        RadarInputError: ``points`` is not (N, ≥4).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 4:
        raise RadarInputError(f"radar points: shape {pts.shape} is not (N, >=4)")
    finite = np.asarray(np.isfinite(pts[:, :4]).all(axis=1))
    d = radial_directions(np.where(finite[:, None], pts[:, :3], 0.0))
    vr = np.where(finite, pts[:, 3], 0.0)
    usable = finite & (np.linalg.norm(d, axis=1) > 0.5)
    idx = np.flatnonzero(usable)
    if len(idx) < max(min_inliers, 3):
        return None
    A, b = -d[idx], vr[idx]
    best: np.ndarray = np.zeros(len(idx), bool)
    if prior is not None:
        best = np.abs(A @ np.asarray(prior, float) - b) < threshold
    # rng.choice(len(idx), 3, replace=False) drawn ``iterations`` times from default_rng(seed)
    picks = minimal_draws(seed, len(idx), iterations)
    # every draw's model at once; the first with the most inliers wins, as drawn one by one
    models, solvable = solve_each(A[picks.reshape(-1, 3)], b[picks.reshape(-1, 3)])
    if prior is not None:
        solvable &= ~(np.linalg.norm(models - prior, axis=1) > prior_radius)
    if solvable.any():
        inliers_of = np.abs(A @ models[solvable].T - b[:, None]) < threshold  # (N, draws)
        counts = inliers_of.sum(axis=0)
        top = int(np.argmax(counts))
        if counts[top] > best.sum():
            best = inliers_of[:, top]
    for _ in range(2):  # refit and re-select
        if best.sum() < 3:
            return None
        v, *_ = np.linalg.lstsq(A[best], b[best], rcond=None)
        best = np.abs(A @ v - b) < threshold
    for _ in range(irls_steps):
        r = A @ v - b
        w = np.where(np.abs(r) < 3 * threshold, 1.0 / (1.0 + (r / threshold) ** 2), 0.0)
        if np.count_nonzero(w) < 3:
            break
        sw = np.sqrt(w)
        v = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)[0]
        best = np.abs(A @ v - b) < threshold
    n = int(best.sum())
    if n < min_inliers or n < min_inlier_share * len(idx):
        return None
    resid = A[best] @ v - b[best]
    sigma2 = max(float(resid @ resid) / max(n - 3, 1), 0.02**2)
    info = A[best].T @ A[best]
    if np.linalg.cond(info) > 1e6:
        return None
    inliers = np.zeros(len(pts), bool)
    inliers[idx[best]] = True
    return EgoVelocity(v, np.linalg.inv(info) * sigma2, inliers, float(np.sqrt(sigma2)))
