"""Dense optical flow: the forward–backward check made at the sampled pixels only."""

from __future__ import annotations

import cv2
import numpy as np

from supervision.optical import DenseFlow, bilinear, dense_flow, finest_factor, resized_at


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


def _full_dis(g1: np.ndarray, g2: np.ndarray, preset: int, finest: int) -> DenseFlow:
    """DIS on the full images, as the labeler ran it before the finest-level shortcut."""
    dis = cv2.DISOpticalFlow_create(preset)  # type: ignore[attr-defined]
    dis.setFinestScale(finest)
    return DenseFlow(dis.calc(g1, g2, None), dis.calc(g2, g1, None), fb_max_px=1.0)


def test_flow_at_the_finest_level_samples_exactly_as_dis_on_the_full_images() -> None:
    big = _textured((560, 760), 2)
    g1 = np.ascontiguousarray(big[40:520, 60:700])  # 640 x 480, the simulator's camera
    warped = cv2.warpAffine(big, np.array([[1.01, 0.02, -9.0], [-0.01, 1.0, 4.0]]), (760, 560))
    g2 = np.ascontiguousarray(warped[40:520, 60:700])
    rng = np.random.default_rng(3)
    uv = np.column_stack([rng.uniform(-20, 660, 3000), rng.uniform(-20, 500, 3000)])
    for preset, name, finest in ((0, "ultrafast", 2), (2, "medium", 1), (2, "medium", 2)):
        assert finest_factor(g1.shape, name, finest) == 2**finest
        fast = dense_flow(g1, g2, 1.0, name, finest)
        assert fast.forward.shape == (480 >> finest, 640 >> finest, 2)  # never upsampled
        flow, ok = fast.sample(uv)
        ref_flow, ref_ok = _full_dis(g1, g2, preset, finest).sample(uv)
        assert ok.sum() > 1000
        np.testing.assert_array_equal(ok, ref_ok)
        np.testing.assert_array_equal(flow, ref_flow)


def test_resized_at_is_opencv_bilinear_resize_at_every_pixel() -> None:
    rng = np.random.default_rng(4)
    for src, dst in (((30, 40), (120, 160)), ((120, 188), (480, 752)), ((60, 80), (120, 160))):
        field = rng.normal(0.0, 5.0, (*src, 2)).astype(np.float32)
        ref = cv2.resize(field, dst[::-1], interpolation=cv2.INTER_LINEAR)
        y, x = np.mgrid[0 : dst[0], 0 : dst[1]]
        got = resized_at(field, dst[1], dst[0], x.ravel(), y.ravel()).reshape(ref.shape)
        np.testing.assert_array_equal(got, ref)


def test_images_dis_cannot_shrink_exactly_run_at_full_size() -> None:
    assert finest_factor((480, 640), "ultrafast", 2) == 4
    assert finest_factor((480, 642), "ultrafast", 2) == 1  # not divisible by 4
    assert finest_factor((480, 640), "ultrafast", 0) == 1
    assert finest_factor((40, 48), "ultrafast", 2) == 1  # too small for DIS's levels above 2
    g1 = _textured((482, 642), 5)
    g2 = np.roll(g1, 2, axis=1)
    flow = dense_flow(g1, g2, 1.0, "ultrafast", 2)
    assert flow.image_size is None
    assert flow.forward.shape == (482, 642, 2)
