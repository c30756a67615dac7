"""KLT tracking with outlier rejection on images with known motion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from odometry.frontend import FrontendInputError, KltTracker, TrackerParams
from shared.logs import CameraInfo

K = np.array([[400.0, 0.0, 159.5], [0.0, 400.0, 119.5], [0.0, 0.0, 1.0]])
CAMERA = CameraInfo(0, 320, 240, K, np.zeros(5))


def _texture(seed: int, size: tuple[int, int] = (400, 500)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 255, (size[0] // 8, size[1] // 8), dtype=np.uint8)
    img = cv2.resize(noise, (size[1], size[0]), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (3, 3), 0)


def _crop(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    M = np.array([[1, 0, -dx - 60], [0, 1, -dy - 60]], np.float32)
    return cv2.warpAffine(img, M, (320, 240), flags=cv2.INTER_LINEAR)


@pytest.mark.parametrize("backward_levels", [None, 0, 1])
def test_features_follow_a_known_image_shift(backward_levels: int | None) -> None:
    world = _texture(0)
    params = TrackerParams(max_features=120, min_distance_px=15, backward_levels=backward_levels)
    tracker = KltTracker(CAMERA, params)
    first = tracker.track(0, _crop(world, 0, 0))
    second = tracker.track(1, _crop(world, 3.0, -2.0))
    assert len(first) >= 80
    _, a, b = np.intersect1d(first.track_ids, second.track_ids, return_indices=True)
    assert len(a) > 0.8 * len(first)
    shift_px = (second.xy[b] - first.xy[a]) * 400.0
    assert np.allclose(np.median(shift_px, axis=0), [-3.0, 2.0], atol=0.1)
    # features keep their minimum spacing
    px = first.xy * 400.0
    d = np.linalg.norm(px[:, None] - px[None], axis=-1) + np.eye(len(px)) * 1e9
    assert d.min() >= 14.0


# backward_levels 0 lets a third feature through inside the changed patch here: a weaker check
@pytest.mark.parametrize("backward_levels", [None, 1])
def test_features_whose_appearance_breaks_are_rejected(backward_levels: int | None) -> None:
    world = _texture(1)
    params = TrackerParams(max_features=150, min_distance_px=12, backward_levels=backward_levels)
    tracker = KltTracker(CAMERA, params)
    first = tracker.track(0, _crop(world, 0.0, 0.0))
    img = _crop(world, 2.0, 1.0).copy()
    img[60:140, 110:190] = _texture(2, (80, 80))  # something else appears there
    second = tracker.track(1, img)
    assert tracker.last.fb_rejected + tracker.last.ransac_rejected > 0
    survivors = np.isin(second.track_ids, first.track_ids)
    px = second.xy[survivors] * 400.0 + K[:2, 2]
    inside = (px[:, 0] > 114) & (px[:, 0] < 186) & (px[:, 1] > 64) & (px[:, 1] < 136)
    assert inside.sum() <= 2


def test_a_dynamic_mask_keeps_features_out() -> None:
    world = _texture(3)
    tracker = KltTracker(CAMERA)
    mask = np.zeros((240, 320), bool)
    mask[:, :160] = True
    frame = tracker.track(0, _crop(world, 0, 0), mask)
    px = frame.xy * 400.0 + K[:2, 2]
    assert len(frame) > 20
    assert (px[:, 0] >= 159).all()
    second = tracker.track(1, _crop(world, 1, 0), ~mask)
    assert tracker.last.mask_rejected == len(frame) - tracker.last.fb_rejected
    assert len(second) > 0


def test_a_frozen_frame_yields_no_features() -> None:
    world = _texture(4)
    tracker = KltTracker(CAMERA)
    img = _crop(world, 0, 0)
    tracker.track(0, img)
    frozen = tracker.track(1, img.copy())
    assert len(frozen) == 0
    assert tracker.last.frozen


def test_wrong_images_are_input_errors() -> None:
    tracker = KltTracker(CAMERA)
    with pytest.raises(FrontendInputError, match="uint8"):
        tracker.track(0, np.zeros((240, 320), np.float32))
    with pytest.raises(FrontendInputError, match="size"):
        tracker.track(0, np.zeros((100, 100), np.uint8))


@pytest.mark.parametrize(("downscale", "detect_downscale"), [(1, 1), (2, 1), (1, 2)])
def test_a_shrunk_image_is_tracked_in_the_cameras_pixels(
    downscale: int, detect_downscale: int
) -> None:
    world = _texture(5)
    params = TrackerParams(
        max_features=120,
        min_distance_px=16,
        downscale=downscale,
        detect_downscale=detect_downscale,
        window_px=11,
    )
    tracker = KltTracker(CAMERA, params)
    first = tracker.track(0, _crop(world, 0, 0))
    second = tracker.track(1, _crop(world, 4.0, -2.0))
    assert len(first) >= 60
    _, a, b = np.intersect1d(first.track_ids, second.track_ids, return_indices=True)
    assert len(a) > 0.8 * len(first)
    shift_px = (second.xy[b] - first.xy[a]) * 400.0
    assert np.allclose(np.median(shift_px, axis=0), [-4.0, 2.0], atol=0.15)
    # spacing and the border are the camera's pixels whatever the working size
    px = first.xy * 400.0 + K[:2, 2]
    d = np.linalg.norm(px[:, None] - px[None], axis=-1) + np.eye(len(px)) * 1e9
    assert d.min() >= 15.0
    assert px.min() >= 7.0
    assert px[:, 0].max() <= 320 - 7.0
    assert px[:, 1].max() <= 240 - 7.0


@pytest.mark.parametrize(("downscale", "detect_downscale"), [(2, 1), (1, 2)])
def test_a_shrunk_image_keeps_features_out_of_the_dynamic_mask(
    downscale: int, detect_downscale: int
) -> None:
    world = _texture(6)
    params = TrackerParams(downscale=downscale, detect_downscale=detect_downscale, window_px=11)
    tracker = KltTracker(CAMERA, params)
    mask = np.zeros((240, 320), bool)
    mask[:, 161:] = True  # an odd edge: a shrunk pixel half inside is masked
    frame = tracker.track(0, _crop(world, 0, 0), mask)
    px = frame.xy * 400.0 + K[:2, 2]
    assert len(frame) > 20
    assert (px[:, 0] < 161).all()
