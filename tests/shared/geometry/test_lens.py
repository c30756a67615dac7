"""undistort_points inverts OpenCV's plumb_bob model to convergence, is K^-1 without a lens,
and refuses malformed inputs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shared.geometry import GeometryError, undistort_points

K = np.array([[250.0, 0.0, 159.5], [0.0, 250.0, 119.5], [0.0, 0.0, 1.0]])
LENS = np.array([-0.28, 0.07, 2e-4, -2e-4, 0.0])  # EuRoC cam0-like


def _frame_pixels() -> np.ndarray:
    """Pixels over a 320x240 frame, its corners included."""
    u, v = np.meshgrid(np.linspace(0.0, 319.0, 17), np.linspace(0.0, 239.0, 13))
    return np.stack([u.ravel(), v.ravel()], -1)


def _distort(xy: np.ndarray, D: np.ndarray) -> np.ndarray:
    rays = np.hstack([xy, np.ones((len(xy), 1))])
    pixels, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, D)
    return np.asarray(pixels, np.float64).reshape(-1, 2)


def test_undistorted_points_project_back_onto_their_pixels() -> None:
    pixels = _frame_pixels()
    xy = undistort_points(pixels, K, LENS)
    assert xy.shape == pixels.shape
    assert xy.dtype == np.float64
    assert np.abs(_distort(xy, LENS) - pixels).max() < 1e-6
    default = cv2.undistortPoints(pixels.reshape(-1, 1, 2), K, LENS).reshape(-1, 2)
    assert np.abs(_distort(default, LENS) - pixels).max() > 0.1  # OpenCV's 5 steps fall short


def test_without_a_lens_it_is_the_inverse_camera_matrix() -> None:
    pixels = np.array([[0.0, 0.0], [159.5, 119.5], [319.0, 239.0]])
    expected = (pixels - K[:2, 2]) / np.diag(K)[:2]
    for D in (np.zeros(5), np.zeros(4), np.zeros(0)):
        np.testing.assert_allclose(undistort_points(pixels, K, D), expected, atol=1e-12)
    assert undistort_points(np.zeros((0, 2)), K, LENS).shape == (0, 2)


@pytest.mark.parametrize(
    ("points", "camera", "D", "message"),
    [
        (np.zeros((3, 3)), K, LENS, "points must be (N, 2)"),
        (np.zeros((3, 2)), np.eye(2), LENS, "K must be 3x3"),
        (np.zeros((3, 2)), K, np.zeros(3), "D must have"),
    ],
)
def test_malformed_inputs_are_refused(
    points: np.ndarray, camera: np.ndarray, D: np.ndarray, message: str
) -> None:
    with pytest.raises(GeometryError, match=message.replace("(", r"\(").replace(")", r"\)")):
        undistort_points(points, camera, D)
