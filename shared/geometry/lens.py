"""The inverse of OpenCV's plumb_bob lens model: distorted pixels to normalised coordinates.

One implementation for the simulator (resampling its distorted frames) and the KLT front end
(normalising tracked corners). OpenCV is imported on first use, so importing
:mod:`shared.geometry` stays cheap.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry.errors import GeometryError

#: Iterations of the inverse lens model: converged to 1e-10 (normalised) or 50 steps. OpenCV's
#: default (5 iterations) leaves up to ~0.6 px at the corners of a EuRoC-strength lens
#: (k1 = -0.28).
UNDISTORT_ITERATIONS = 50
UNDISTORT_EPS = 1e-10
_D_LENGTHS = (0, 4, 5, 8, 12, 14)  # the lengths OpenCV's distortion models take


def undistort_points(points: ArrayLike, K: ArrayLike, D: ArrayLike) -> NDArray[np.float64]:
    """(N, 2) distorted pixels → (N, 2) undistorted normalised coordinates ``(x/z, y/z)``.

    ``K`` is the 3x3 camera matrix, ``D`` the plumb_bob coefficients ``(k1, k2, p1, p2[, k3])``
    (or one of OpenCV's longer models: 8, 12 or 14 values).
    With a non-zero ``D`` the inverse is iterated to convergence (:data:`UNDISTORT_EPS` or
    :data:`UNDISTORT_ITERATIONS`); an all-zero or empty ``D`` is the pinhole ``K^-1``.

    Raises:
        GeometryError: ``points`` is not (N, 2), ``K`` not 3x3, or ``D`` not 0, 4 or 5 long.
    """
    import cv2  # imported here: shared.geometry is used where OpenCV is not needed

    pts = np.asarray(points, np.float64)
    camera = np.asarray(K, np.float64)
    coeffs = np.asarray(D, np.float64).ravel()
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise GeometryError(f"undistort_points: points must be (N, 2), got {pts.shape}")
    if camera.shape != (3, 3):
        raise GeometryError(f"undistort_points: K must be 3x3, got {camera.shape}")
    if coeffs.size not in _D_LENGTHS:
        raise GeometryError(f"undistort_points: D must have {_D_LENGTHS} values, got {coeffs.size}")
    if len(pts) == 0:
        return np.zeros((0, 2))
    src = pts.reshape(-1, 1, 2)
    if not coeffs.any():
        out = cv2.undistortPoints(src, camera, coeffs)
    else:
        criteria = (
            cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
            UNDISTORT_ITERATIONS,
            UNDISTORT_EPS,
        )
        out = cv2.undistortPoints(src, camera, coeffs, R=None, P=None, criteria=criteria)
    return np.asarray(out, np.float64).reshape(-1, 2)
