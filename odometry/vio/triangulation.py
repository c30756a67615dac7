"""Midpoint triangulation of feature tracks, many tracks at once.

The smoother tries every pending track at every keyframe (most fail for want of parallax), and
re-triangulates every landmark before each hindsight re-solve: tens of thousands of tiny
problems per minute of drive. Solving all tracks with the same number of views in one set of
array operations costs about what one track cost alone.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from odometry.vio.params import VioParams
from shared.geometry import solve_each

MIN_PARALLAX_RAD = np.deg2rad(1.0)
MIN_DEPTH_M = 0.3


def triangulate(T_world_camera: np.ndarray, xy: np.ndarray, params: VioParams) -> np.ndarray | None:
    """The landmark (3,) seen at normalised ``xy`` (n, 2) from cameras ``T_world_camera``
    (n, 4, 4), or None unless it is well conditioned: enough parallax, in front of every
    camera, nearer than ``max_landmark_distance``, every reprojection within the threshold."""
    points, ok = triangulate_many(T_world_camera[None], xy[None], params)
    return points[0] if ok[0] else None


def triangulate_tracks(
    T_world_camera: Sequence[np.ndarray], xy: Sequence[np.ndarray], params: VioParams
) -> list[np.ndarray | None]:
    """:func:`triangulate` of each track ``i`` (``T_world_camera[i]`` (n_i, 4, 4), ``xy[i]``
    (n_i, 2)), all tracks solved together: each is padded at its front to the longest, and the
    padding views count for nothing (the same bytes as the track alone)."""
    if not len(xy):
        return []
    cameras = np.concatenate([np.asarray(t, float).reshape(-1, 4, 4) for t in T_world_camera])
    lengths = np.array([len(views) for views in xy])
    flat_xy = np.concatenate([np.asarray(v, float).reshape(-1, 2) for v in xy])
    return triangulate_indexed(cameras, np.arange(len(cameras)), lengths, flat_xy, params)


def triangulate_indexed(
    cameras: np.ndarray,
    rows: np.ndarray,
    lengths: np.ndarray,
    xy: np.ndarray,
    params: VioParams,
) -> list[np.ndarray | None]:
    """:func:`triangulate_tracks` of tracks given flat: track ``i``'s views are the next
    ``lengths[i]`` entries of ``rows`` (indices into ``cameras`` (K, 4, 4)) and of ``xy``
    (N, 2), tracks one after another. Tracks that share keyframes share their cameras, so
    no per-track array is built (the same bytes as :func:`triangulate_tracks`)."""
    if not len(lengths):
        return []
    lengths = np.asarray(lengths)
    n = int(lengths.max())
    valid = np.arange(n)[None, :] >= (n - lengths)[:, None]  # (m, n): real views at the end
    T = np.repeat(np.repeat(np.eye(4)[None, None], len(lengths), axis=0), n, axis=1)
    T[valid] = cameras[rows]
    obs = np.zeros((len(lengths), n, 2))
    obs[valid] = xy
    points, ok = triangulate_many(T, obs, params, valid)
    return [point if good else None for point, good in zip(points, ok, strict=True)]


def triangulate_many(
    T_world_camera: np.ndarray,
    xy: np.ndarray,
    params: VioParams,
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (m, 3) of ``m`` tracks of ``n`` views each (``T_world_camera`` (m, n, 4, 4),
    ``xy`` (m, n, 2)) and whether each is well conditioned (m,), as :func:`triangulate`.

    ``valid`` (m, n): which views are real (None: all). The views that are not must come
    before every real one of their track (its last view is the reference) and count for
    nothing: they add exact zeros to the sums and are skipped by every check.
    """
    R = T_world_camera[..., :3, :3]
    c = T_world_camera[..., :3, 3]
    rays = np.einsum("mnij,mnj->mni", R, np.concatenate([xy, np.ones((*xy.shape[:2], 1))], 2))
    d = rays / np.linalg.norm(rays, axis=2, keepdims=True)
    cos = np.einsum("mni,mi->mn", d, d[:, -1])
    cos_max = np.min(cos if valid is None else np.where(valid, cos, np.inf), axis=1)
    ok = ~(cos_max > np.cos(MIN_PARALLAX_RAD))
    P = np.eye(3) - d[..., :, None] * d[..., None, :]  # (m, n, 3, 3)
    if valid is not None:
        P[~valid] = 0.0
    A = P.sum(axis=1)
    b = np.einsum("mnij,mnj->mi", P, c)
    points = np.zeros((len(xy), 3))
    idx = np.flatnonzero(ok)
    solved, solvable = solve_each(A[idx], b[idx])
    points[idx[solvable]] = solved[solvable]
    ok[idx[~solvable]] = False
    local = np.einsum("mnji,mnj->mni", R, points[:, None] - c)  # camera coordinates
    z = local[..., 2]
    near = z < MIN_DEPTH_M
    ok &= ~np.any(near if valid is None else near & valid, axis=1)
    ok &= ~(np.linalg.norm(points - c[:, -1], axis=1) > params.max_landmark_distance)
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.linalg.norm(local[..., :2] / z[..., None] - xy, axis=2)
    off = err > params.outlier_threshold
    ok &= ~np.any(off if valid is None else off & valid, axis=1)
    return points, ok
