"""Up-to-scale structure of a short window from vision alone (the first step of a VINS-style
start): a reference pair by the essential matrix, its tracks triangulated, every other frame
placed by PnP and its new tracks triangulated in turn.

Coordinates are normalised (the intrinsics removed), so the "camera matrix" is the identity.
Only the rotations are used downstream (they fix the gyro bias), so no bundle adjustment:
PnP rotations of a well-triangulated window are good to a small fraction of a degree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from odometry.vio.records import FeatureFrame

_MIN_PAIR_TRACKS = 10  # tracks the reference pair shares (15 per frame must do)
_MIN_INLIERS = 8  # the essential matrix needs a few more than its 5 points
_MIN_PNP_POINTS = 6
_RANSAC_THRESHOLD = 3e-3  # normalised (1.5 px at f = 500)
_MAX_REPROJECTION = 1e-2  # a triangulated point farther off in either view is dropped
_MIN_RAY_ANGLE = np.radians(1.0)  # a point seen under less parallax is too uncertain to use
_PNP_THRESHOLD = 6e-3  # normalised; the triangulated points carry their own error


@dataclass(frozen=True)
class WindowStructure:
    """Camera poses of a window in the first frame's camera frame, translation up to scale.

    ``R_c0_ck`` (K, 3, 3) rotates camera-k vectors into camera 0; ``c_k`` (K, 3) are the
    centres; ``points`` how many tracks were triangulated.
    """

    R_c0_ck: np.ndarray
    c_k: np.ndarray
    points: int


def window_structure(frames: Sequence[FeatureFrame], min_parallax: float) -> WindowStructure | None:
    """The structure of ``frames`` or None: no pair with the first frame has
    ``min_parallax`` (median displacement) and enough tracks, or a frame cannot be placed."""
    pair = _reference_pair(frames, min_parallax)
    if pair is None:
        return None
    b, R_b0, t_b0 = pair
    T_ck_c0: dict[int, np.ndarray] = {0: np.eye(4), b: _pose(R_b0, t_b0)}
    points: dict[int, tuple[np.ndarray, float]] = {}
    _triangulate(frames, 0, b, T_ck_c0, points)
    for k in [*range(1, b), *range(b + 1, len(frames))]:
        T = _pnp(frames[k], points)
        if T is None:
            return None
        T_ck_c0[k] = T
        for j in sorted(T_ck_c0):  # the oldest first: the widest baseline
            if j != k:
                _triangulate(frames, j, k, T_ck_c0, points)
    R = np.array([T_ck_c0[k][:3, :3].T for k in range(len(frames))])
    c = np.array([-T_ck_c0[k][:3, :3].T @ T_ck_c0[k][:3, 3] for k in range(len(frames))])
    return WindowStructure(R, c, len(points))


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.ravel(t)
    return T


def _common(a: FeatureFrame, b: FeatureFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ids, ia, ib = np.intersect1d(a.track_ids, b.track_ids, return_indices=True)
    return ids, a.xy[ia], b.xy[ib]


def _reference_pair(
    frames: Sequence[FeatureFrame], min_parallax: float
) -> tuple[int, np.ndarray, np.ndarray] | None:
    """(b, R, t) of the latest frame ``b`` that still shares enough tracks with frame 0 (the
    widest baseline), if they moved at least ``min_parallax`` and give an essential matrix
    (``x_b = R x_0 + t``, ``|t| = 1``)."""
    b = 0
    while b + 1 < len(frames) and len(_common(frames[0], frames[b + 1])[0]) >= _MIN_PAIR_TRACKS:
        b += 1
    if b == 0:
        return None
    _, x0, xb = _common(frames[0], frames[b])
    if np.median(np.linalg.norm(x0 - xb, axis=1)) < min_parallax:
        return None
    E, inliers = cv2.findEssentialMat(
        x0, xb, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=_RANSAC_THRESHOLD
    )
    if E is None or E.shape != (3, 3) or int(inliers.sum()) < _MIN_INLIERS:
        return None
    # far points are fine (depth in units of the baseline): OpenCV's default drops beyond 50
    good, R, t, _, _ = cv2.recoverPose(
        E, x0, xb, np.eye(3), distanceThresh=1e6, mask=inliers.copy()
    )
    if good < 0.8 * int(inliers.sum()):
        return None
    return b, R, t.ravel()


def _triangulate(
    frames: Sequence[FeatureFrame],
    i: int,
    j: int,
    T_ck_c0: dict[int, np.ndarray],
    points: dict[int, tuple[np.ndarray, float]],
) -> None:
    """Triangulate the tracks frames ``i`` and ``j`` share into ``points`` (id → (point in
    camera 0, parallax angle)): in front of both cameras, reprojecting within
    ``_MAX_REPROJECTION``, seen under at least ``_MIN_RAY_ANGLE``, and replacing an earlier
    point only when seen under more parallax (a wider baseline fixes its depth better)."""
    ids, xi, xj = _common(frames[i], frames[j])
    if not len(ids):
        return
    Ti, Tj = T_ck_c0[i], T_ck_c0[j]
    X = cv2.triangulatePoints(Ti[:3], Tj[:3], xi.T, xj.T)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (X[:3] / X[3]).T
        good = np.isfinite(X).all(axis=1) & _fits(Ti, X, xi) & _fits(Tj, X, xj)
    ri = X - (-Ti[:3, :3].T @ Ti[:3, 3])
    rj = X - (-Tj[:3, :3].T @ Tj[:3, 3])
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.einsum("ni,ni->n", ri, rj) / (
            np.linalg.norm(ri, axis=1) * np.linalg.norm(rj, axis=1)
        )
    angle = np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0))
    for n in np.flatnonzero(good & (angle >= _MIN_RAY_ANGLE)):
        tid = int(ids[n])
        if tid not in points or angle[n] > points[tid][1]:
            points[tid] = (X[n], float(angle[n]))


def _fits(T: np.ndarray, points: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) whether ``points`` (camera 0) are in front of camera ``T`` and reproject within
    ``_MAX_REPROJECTION`` of ``xy``."""
    q = points @ T[:3, :3].T + T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.linalg.norm(q[:, :2] / q[:, 2:3] - xy, axis=1)
    return (q[:, 2] > 1e-6) & (err < _MAX_REPROJECTION)


def _pnp(frame: FeatureFrame, points: dict[int, tuple[np.ndarray, float]]) -> np.ndarray | None:
    """T_ck_c0 of ``frame`` from its triangulated tracks, or None with too few of them."""
    seen = [
        (p[0], xy)
        for tid, xy in zip(frame.track_ids.tolist(), frame.xy, strict=True)
        if (p := points.get(tid)) is not None
    ]
    if len(seen) < _MIN_PNP_POINTS:
        return None
    obj = np.array([p for p, _ in seen], np.float64)
    img = np.array([xy for _, xy in seen], np.float64)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(
        obj,
        img,
        np.eye(3),
        None,
        reprojectionError=_PNP_THRESHOLD,
        iterationsCount=100,
        flags=cv2.SOLVEPNP_EPNP,
    )
    if not ok or inliers is None or len(inliers) < _MIN_PNP_POINTS:
        return None
    idx = inliers.ravel().astype(np.int64)
    ok, rvec, tvec = cv2.solvePnP(
        obj[idx],
        img[idx],
        np.eye(3),
        None,
        rvec,
        tvec,
        useExtrinsicGuess=True,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    if not ok:
        return None
    R, _ = cv2.Rodrigues(rvec)
    return _pose(R, tvec)
