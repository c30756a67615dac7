"""The labeler's decoded-image cache: each image decoded once while it is in use, and only the
most recently used kept."""

from __future__ import annotations

import cv2
import numpy as np

from shared.logs import read_log
from supervision.optical import shrink
from supervision.sources import Images, texture_mask
from tests.supervision.drives import Drive


def test_an_image_in_use_is_decoded_once_and_equals_a_fresh_decode(drive: Drive) -> None:
    log = read_log(drive.mcap)
    images = Images(log, keep=2)
    for k in (0, 1, 1, 0, 1):  # two consecutive pairs' images, asked again and again
        got = images.gray(k)
        assert got is not None
        np.testing.assert_array_equal(got, log.images[k].decode(grayscale=True))
    assert images.texture(0) is not None
    assert images.texture(1) is not None
    assert images.decoded == 2


def test_only_the_most_recently_used_images_stay(drive: Drive) -> None:
    log = read_log(drive.mcap)
    images = Images(log, keep=2)
    for k in range(5):
        images.texture(k)
    assert images.decoded == 5
    images.gray(4)
    images.gray(3)
    assert images.decoded == 5  # the last two are kept
    images.gray(0)
    assert images.decoded == 6  # an older one was dropped: decoded again
    first = Images(log).texture(0)
    again = images.texture(0)
    assert first is not None
    assert again is not None
    np.testing.assert_array_equal(again, first)


def test_shrunk_copies_and_textured_shares_are_made_once_per_image(drive: Drive) -> None:
    log = read_log(drive.mcap)
    images = Images(log, keep=2)
    for k in (0, 1, 1, 0):
        small = images.shrunk(k, 4)
        gray = log.images[k].decode(grayscale=True)
        assert small is not None
        np.testing.assert_array_equal(small, shrink(gray, 4))
        mask = texture_mask(gray, 4.0, 15)
        assert images.textured_share(k) == float(mask.mean())
    assert images.decoded == 2
    assert images.shrunk(0, 1) is images.gray(0)  # factor 1: the image itself


def _float_sobel_mask(gray: np.ndarray, gradient_min: float, window_px: int) -> np.ndarray:
    """The texture mask as first written: OpenCV's float Sobel of the smoothed image."""
    smooth = cv2.GaussianBlur(gray, (5, 5), 0)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    strong = (cv2.magnitude(gx, gy) > gradient_min).astype(np.uint8)
    return cv2.dilate(strong, np.ones((window_px, window_px), np.uint8)).astype(bool)


def test_texture_mask_equals_the_float_sobel_mask_at_any_gradient(drive: Drive) -> None:
    log = read_log(drive.mcap)
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (120, 160), dtype=np.uint8)  # the steepest gradients there are
    ramp = np.tile(np.arange(160, dtype=np.uint8), (120, 1))  # a gradient at a threshold
    for gray in (log.images[0].decode(grayscale=True), noise, ramp):
        for gradient_min in (0.0, 4.0, 8.0, 17.3, 900.0):
            mask = texture_mask(gray, gradient_min, 7)
            np.testing.assert_array_equal(mask, _float_sobel_mask(gray, gradient_min, 7))
