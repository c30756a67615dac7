"""Dense optical flow: the forward–backward check made at the sampled pixels only."""

from __future__ import annotations

import cv2
import numpy as np

from supervision.optical import DenseFlow, bilinear, dense_flow


def _textured(shape: tuple[int, int], seed: int) -> np.ndarray:
    noise = np.random.default_rng(seed).random(shape).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 3.0)
    return cv2.normalize(smooth, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def test_a_shifted_image_gives_its_shift_and_passes_the_round_trip_check() -> None:
    big = _textured((200, 260), 0)
    g1 = np.ascontiguousarray(big[20:180, 20:240])
    g2 = np.ascontiguousarray(big[20:180, 17:237])  # content moves 3 px right
    flow = dense_flow(g1, g2, fb_max_px=1.0)
    uv = np.array([[60.0, 60.0], [110.0, 80.0], [150.0, 100.0]])
    f, ok = flow.sample(uv)
    assert ok.all()
    np.testing.assert_allclose(f, [[3.0, 0.0]] * 3, atol=0.5)


def test_samples_outside_the_image_or_failing_the_round_trip_are_invalid() -> None:
    fwd = np.zeros((10, 10, 2), np.float32)
    fwd[..., 0] = 2.0
    bwd = np.zeros((10, 10, 2), np.float32)
    bwd[..., 0] = -2.0
    bwd[:, 6:, 0] = 0.0  # the way back fails right of column 6
    flow = DenseFlow(fwd, bwd, fb_max_px=1.0)
    _, ok = flow.sample(np.array([[1.0, 1.0], [5.0, 5.0], [-3.0, 2.0], [9.0, 9.0]]))
    assert ok.tolist() == [True, False, False, False]  # 9 + 2 lands outside


def test_bilinear_matches_opencv_remap_inside_the_image() -> None:
    img = np.random.default_rng(1).random((12, 15, 2)).astype(np.float32)
    x = np.array([0.0, 3.25, 7.5, 13.9])
    y = np.array([0.0, 2.75, 10.1, 5.5])
    mx, my = x.astype(np.float32)[None], y.astype(np.float32)[None]
    ref = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
    np.testing.assert_allclose(bilinear(img, x, y), ref, atol=1e-2)
