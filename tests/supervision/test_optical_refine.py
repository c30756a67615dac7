"""Lucas-Kanade refinement of DIS's flow at the sampled pixels: small movers keep their image
motion, which DIS at its finest level (a quarter-size image) pulls toward the background."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from supervision.config import SupervisionConfig
from supervision.optical import DenseFlow, dense_flow, lucas_kanade

SHIFT_PX = 3.0
CAR = (240, 300, 16, 24)  # row, column, height, width of a far car in a 640 x 480 image


def _textured(shape: tuple[int, int], seed: int) -> np.ndarray:
    noise = np.random.default_rng(seed).random(shape).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 1.5)
    return cv2.normalize(smooth, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _small_mover() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Images 1, 2 of a static scene with a 24 x 16 px object moving 3 px right, and pixels on
    the object (3) and on the background (1)."""
    background = _textured((480, 640), 0)
    y, x, h, w = CAR
    obj = _textured((h, w), 1)
    g1, g2 = background.copy(), background.copy()
    g1[y : y + h, x : x + w] = obj
    g2[y : y + h, x + 3 : x + 3 + w] = obj
    uv = np.array([[x + 12.0, y + 8.0], [x + 8.0, y + 5.0], [x + 16.0, y + 11.0], [100.0, 100.0]])
    return g1, g2, uv


def _flow(refine_win_px: int | None) -> DenseFlow:
    g1, g2, _ = _small_mover()
    config = SupervisionConfig()
    flow = dense_flow(g1, g2, config.fb_max_px, config.flow_preset, config.flow_finest_scale)
    return replace(flow, images=(g1, g2), refine_win_px=refine_win_px)


def test_dis_at_its_finest_level_pulls_a_small_mover_toward_the_background() -> None:
    """Why the refinement exists: DIS alone reads well under the object's motion."""
    f, ok = _flow(None).sample(_small_mover()[2])
    assert ok.all()
    assert (f[:3, 0] < 0.7 * SHIFT_PX).all()


def test_the_refined_flow_reads_the_movers_motion_and_the_still_background() -> None:
    f, ok = _flow(9).sample(_small_mover()[2])
    assert ok.all()  # the refined flows both ways pass the round trip
    np.testing.assert_allclose(f[:3], [[SHIFT_PX, 0.0]] * 3, atol=0.1)
    np.testing.assert_allclose(f[3], [0.0, 0.0], atol=0.1)


def test_only_the_marked_samples_are_refined() -> None:
    uv = _small_mover()[2]
    plain, _ = _flow(None).sample(uv)
    marked = np.array([True, False, True, False])
    f, ok = _flow(9).sample(uv, refine=marked)
    assert ok.all()
    np.testing.assert_allclose(f[[0, 2], 0], SHIFT_PX, atol=0.1)
    np.testing.assert_array_equal(f[[1, 3]], plain[[1, 3]])  # DIS's own values, untouched


def test_the_labeler_refines_far_points_by_default() -> None:
    assert SupervisionConfig().flow_refine_win_px == 9
    assert SupervisionConfig().flow_refine_min_range_m == 20.0


def test_without_the_refinement_the_config_hash_is_the_one_before_it_existed() -> None:
    off = SupervisionConfig(flow_refine_win_px=None)
    assert off.config_hash() == "db10686662249100"  # shards labelled before keep their key
    assert SupervisionConfig().config_hash() != "db10686662249100"


def test_a_point_lucas_kanade_loses_keeps_its_start() -> None:
    g1, g2, _ = _small_mover()
    start = np.array([[1.5, -0.5], [2.0, 1.0]])
    x, y = np.array([-50.0, 312.0]), np.array([-50.0, 248.0])  # the first is off the image
    out = lucas_kanade(g1, g2, x, y, start, 9)
    np.testing.assert_array_equal(out[0], start[0])
    assert out[1] == pytest.approx([SHIFT_PX, 0.0], abs=0.1)


def test_no_points_give_no_flow() -> None:
    g1, g2, _ = _small_mover()
    empty = np.zeros(0)
    assert lucas_kanade(g1, g2, empty, empty, np.zeros((0, 2)), 9).shape == (0, 2)
