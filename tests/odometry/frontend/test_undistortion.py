"""The front end undistorts feature points with the camera's plumb_bob D: corners found in a
frame the simulator's lens distorted land where the pinhole render put them."""

from __future__ import annotations

import cv2
import numpy as np

from odometry.frontend import KltTracker
from shared.logs import CameraInfo
from sim.camera import distort, render_camera
from sim.config import CameraConfig
from sim.renderer import CameraImage

LENS = (-0.28, 0.07, 2e-4, -2e-4, 0.0)  # EuRoC cam0-like
SQUARE = 16  # px of the checkerboard in the pinhole render


def _checkerboard(w: int, h: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    board = ((xx // SQUARE + yy // SQUARE) % 2 * 160 + 48).astype(np.uint8)
    return np.repeat(board[:, :, None], 3, axis=2)


def test_distorted_corners_undistort_onto_the_pinhole_corners_within_a_fraction_of_a_px() -> None:
    config = CameraConfig(width=320, height=240, fx=250.0, fy=250.0, distortion=LENS)
    w, h = config.width, config.height
    pinhole = CameraImage(_checkerboard(w, h), np.zeros((h, w), np.int32), None)
    gray = cv2.cvtColor(distort(pinhole, config).rgb, cv2.COLOR_RGB2GRAY)
    info = CameraInfo(0, w, h, config.intrinsics(), np.asarray(config.distortion))
    tracker = KltTracker(info)
    found = cv2.goodFeaturesToTrack(gray, 400, 0.05, 8.0, blockSize=7)
    corners = cv2.cornerSubPix(
        gray,
        found.astype(np.float32),
        (4, 4),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4),
    ).reshape(-1, 2)
    Kr = render_camera(config).intrinsics()
    pixels = tracker.normalise(corners) @ Kr[:2, :2].T + Kr[:2, 2]  # in the pinhole render
    truth = np.round((pixels + 0.5) / SQUARE) * SQUARE - 0.5  # the nearest board corner
    inner = np.all((truth > SQUARE) & (truth < [w - SQUARE, h - SQUARE]), axis=1)
    err = np.linalg.norm(pixels - truth, axis=1)[inner]
    assert len(err) > 60
    assert np.median(err) < 0.1
    assert np.percentile(err, 95) < 0.3
    pinhole_only = KltTracker(CameraInfo(0, w, h, config.intrinsics(), np.zeros(5)))
    wrong = pinhole_only.normalise(corners) @ Kr[:2, :2].T + Kr[:2, 2]
    assert np.median(np.linalg.norm(wrong - truth, axis=1)[inner]) > 2.0  # D matters


def test_a_pinhole_camera_normalises_by_k_alone() -> None:
    K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
    tracker = KltTracker(CameraInfo(0, 640, 480, K, np.zeros(5)))
    px = np.array([[0.0, 0.0], [319.5, 239.5], [639.0, 479.0]])
    assert np.allclose(tracker.normalise(px), (px - K[:2, 2]) / 500.0, rtol=0, atol=1e-12)
