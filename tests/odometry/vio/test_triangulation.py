"""Midpoint triangulation: one track, and many tracks solved together give the same points."""

from __future__ import annotations

import numpy as np

from odometry.vio.params import VioParams
from odometry.vio.triangulation import (
    triangulate,
    triangulate_indexed,
    triangulate_many,
    triangulate_tracks,
)


def _cameras(centres: np.ndarray) -> np.ndarray:
    """Cameras looking along world +z (identity rotation) at ``centres`` (n, 3)."""
    T = np.repeat(np.eye(4)[None], len(centres), axis=0)
    T[:, :3, 3] = centres
    return T


def _views(T_wc: np.ndarray, point: np.ndarray) -> np.ndarray:
    local = point[None] - T_wc[:, :3, 3]  # identity rotations
    return local[:, :2] / local[:, 2:3]


def test_a_point_seen_with_parallax_is_recovered() -> None:
    T = _cameras(np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0.1, 0]]))
    point = np.array([1.0, -0.5, 8.0])
    got = triangulate(T, _views(T, point), VioParams())
    assert got is not None
    np.testing.assert_allclose(got, point, atol=1e-9)


def test_no_parallax_behind_the_cameras_or_too_far_is_refused() -> None:
    params = VioParams()
    still = _cameras(np.zeros((3, 3)))
    assert triangulate(still, _views(still, np.array([0.0, 0, 5])), params) is None
    moving = _cameras(np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]]))
    behind = np.array([0.5, 0.0, -5.0])  # the rays' lines meet there, behind every camera
    assert triangulate(moving, _views(moving, behind), params) is None
    far = np.array([0.0, 0.0, params.max_landmark_distance * 1.5])
    wide = _cameras(np.array([[-40.0, 0, 0], [0, 0, 0], [40.0, 0, 0]]))
    assert triangulate(wide, _views(wide, far), params) is None


def test_tracks_solved_together_match_each_solved_alone() -> None:
    rng = np.random.default_rng(3)
    params = VioParams()
    cameras, views = [], []
    for i in range(40):
        n = 3 + i % 4  # groups of several lengths, in mixed order
        T = _cameras(np.column_stack([np.linspace(0, rng.uniform(0, 1.5), n), np.zeros((n, 2))]))
        point = rng.uniform([-5, -2, 2], [5, 2, 60])
        xy = _views(T, point) + rng.normal(0, 0.003 * (i % 3 == 0), (n, 2))
        cameras.append(T)
        views.append(xy)
    together = triangulate_tracks(cameras, views, params)
    alone = [triangulate(T, xy, params) for T, xy in zip(cameras, views, strict=True)]
    assert sum(p is None for p in alone) not in (0, len(alone))  # both outcomes exercised
    for a, b in zip(together, alone, strict=True):
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            np.testing.assert_array_equal(a, b)


def test_padding_views_count_for_nothing() -> None:
    """Views marked not valid, before a track's real ones, change no byte of its point or its
    verdict, even where they alone would fail every check (behind, off, no parallax)."""
    params = VioParams()
    T = _cameras(np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0.1, 0]]))
    point = np.array([1.0, -0.5, 8.0])
    xy = _views(T, point)
    alone, ok_alone = triangulate_many(T[None], xy[None], params)
    pad = _cameras(np.array([[3.0, 2.0, 20.0], [-4.0, 1.0, 30.0]]))  # the point is behind both
    padded_T = np.concatenate([pad, T])[None]
    padded_xy = np.concatenate([np.array([[5.0, -3.0], [0.0, 0.0]]), xy])[None]
    valid = np.array([[False, False, True, True, True]])
    got, ok = triangulate_many(padded_T, padded_xy, params, valid)
    assert ok_alone[0]
    assert ok[0]
    np.testing.assert_array_equal(got, alone)
    _, ok_unmasked = triangulate_many(padded_T, padded_xy, params)
    assert not ok_unmasked[0]  # the same views, counted, would refuse the track


def test_tracks_given_by_shared_camera_rows_match_tracks_given_alone() -> None:
    """Tracks that index one array of keyframe cameras (as the graph passes them) get the
    same bytes and verdicts as the same tracks with their own camera arrays."""
    rng = np.random.default_rng(5)
    params = VioParams()
    keyframes = _cameras(np.column_stack([np.linspace(0, 2.0, 12), np.zeros((12, 2))]))
    rows, views, cameras = [], [], []
    for i in range(30):
        n = 3 + i % 5
        start = int(rng.integers(0, 12 - n + 1))
        idx = np.arange(start, start + n)
        point = rng.uniform([-5, -2, 2], [5, 2, 80])
        xy = _views(keyframes[idx], point) + rng.normal(0, 0.004 * (i % 4 == 0), (n, 2))
        rows.append(idx)
        views.append(xy)
        cameras.append(keyframes[idx])
    lengths = np.array([len(r) for r in rows])
    indexed = triangulate_indexed(
        keyframes, np.concatenate(rows), lengths, np.concatenate(views), params
    )
    alone = triangulate_tracks(cameras, views, params)
    assert sum(p is None for p in alone) not in (0, len(alone))  # both outcomes exercised
    for a, b in zip(indexed, alone, strict=True):
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            np.testing.assert_array_equal(a, b)
    assert (
        triangulate_indexed(keyframes, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)), params)
        == []
    )
