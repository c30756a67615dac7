"""Landmarks re-triangulated from solved poses (the hindsight solve's second start), and their
reprojection errors as the factors give them."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from odometry.vio import FeatureFrame, VioParams
from odometry.vio.graph import VisualInertialGraph, group_medians
from shared.geometry import se3_inv, transform_points
from tests.labeler.synthetic import T_BODY_CAMERA


def _poses(n: int, step_m: float) -> list[np.ndarray]:
    """Body poses driving along world x."""
    out = []
    for k in range(n):
        T = np.eye(4)
        T[0, 3] = k * step_m
        out.append(T)
    return out


def test_landmarks_follow_the_poses_they_are_re_triangulated_from() -> None:
    params = VioParams()
    graph = VisualInertialGraph(params, T_BODY_CAMERA)
    truth = _poses(6, 1.0)
    points = np.array([[12.0, 4.0, 1.0], [15.0, -5.0, 2.0], [9.0, 3.0, -1.0]])
    # a sweep that ran away in scale: it believes the car moved 0.6 m per keyframe
    swept = _poses(6, 0.6)
    for k, T in enumerate(truth):
        pc = transform_points(se3_inv(T @ T_BODY_CAMERA), points)
        frame = FeatureFrame(k * 100_000_000, np.arange(3, dtype=np.int64), pc[:, :2] / pc[:, 2:])
        graph.observe(k, k * 0.1, frame, dict(enumerate(swept)))
    assert graph.n_landmarks == 3
    values = gtsam.Values()
    for k, T in enumerate(swept):
        values.insert(X(k), gtsam.Pose3(T))
    for j in range(3):
        values.insert(L(j), graph.values.atPoint3(L(j)))
    before = np.array([values.atPoint3(L(j)) for j in range(3)])
    assert np.abs(before - points).max() > 1.0  # triangulated at the sweep's wrong scale

    solved = gtsam.Values(values)
    for k, T in enumerate(truth):  # what a hindsight solve would put the poses at
        solved.update(X(k), gtsam.Pose3(T))
    again = graph.retriangulated(solved)
    after = np.array([again.atPoint3(L(j)) for j in range(3)])
    assert np.allclose(after, points, atol=1e-6)
    assert np.allclose(again.atPose3(X(3)).matrix(), truth[3])
    assert np.allclose(values.atPoint3(L(0)), before[0])  # the input is left alone


def _observed_graph() -> tuple[VisualInertialGraph, list[np.ndarray], np.ndarray]:
    graph = VisualInertialGraph(VioParams(), T_BODY_CAMERA)
    truth = _poses(6, 1.0)
    points = np.array([[12.0, 4.0, 1.0], [15.0, -5.0, 2.0], [9.0, 3.0, -1.0], [20.0, 1.0, 0.5]])
    for k, T in enumerate(truth):
        pc = transform_points(se3_inv(T @ T_BODY_CAMERA), points)
        frame = FeatureFrame(k * 100_000_000, np.arange(4, dtype=np.int64), pc[:, :2] / pc[:, 2:])
        graph.observe(k, k * 0.1, frame, dict(enumerate(truth)))
    return graph, truth, points


def test_reprojection_errors_are_the_projection_factors_errors() -> None:
    graph, truth, points = _observed_graph()
    assert graph.n_landmarks == 4
    values = gtsam.Values()
    for k, T in enumerate(truth):
        T = T.copy()
        T[1, 3] += 0.05 * k  # poses off the truth: non-zero errors
        values.insert(X(k), gtsam.Pose3(T))
    for j, p in enumerate(points):
        values.insert(L(j), p)
    values.update(L(3), np.array([-30.0, 1.0, 0.5]))  # now behind every camera
    errors = graph.reprojection_errors(values)
    assert sorted(errors) == [0, 1, 2, 3]
    for j, idx in graph.landmark_factors.items():
        factors = [graph.factors[i] for i in idx[1:]]
        want = [np.linalg.norm(f.unwhitenedError(values)) for f in factors]  # type: ignore[attr-defined]
        np.testing.assert_allclose(errors[j], want, rtol=1e-9, atol=1e-12)
    assert np.allclose(errors[3], 2.0 * np.sqrt(2.0))
    assert errors[0].max() > 1e-3
    _, dropped = graph.pruned(values)
    limit = graph.params.outlier_threshold
    assert dropped == sum(np.median(e) > limit for e in errors.values())
    assert 1 <= dropped < 4  # the one behind the cameras among them


def test_group_medians_are_numpys_medians_and_inf_where_not_finite() -> None:
    rng = np.random.default_rng(11)
    counts = rng.integers(1, 9, 300)  # odd and even groups, single views
    values = rng.exponential(0.01, int(counts.sum()))
    values[rng.integers(0, len(values), 20)] = 2.0 * np.sqrt(2.0)  # behind a camera
    values[5] = np.nan
    values[-1] = np.inf
    groups = np.split(values, np.cumsum(counts)[:-1])
    got = group_medians(counts, values)
    for g, m in zip(groups, got, strict=True):
        if np.isfinite(g).all():
            assert m == np.median(g)
        else:
            assert m == np.inf
    assert np.isinf(got).sum() == 2


def test_pending_tracks_keep_every_view_and_triangulate_at_the_poses_handed_last() -> None:
    # 150 features seen from a standstill (no parallax: they stay pending) for 8 keyframes,
    # more observations than the graph's store first holds, then from a moving camera
    rng = np.random.default_rng(3)
    n = 150
    points = np.c_[rng.uniform(8, 30, n), rng.uniform(-6, 6, n), rng.uniform(-1, 2, n)]
    truth = [np.eye(4) for _ in range(8)] + _poses(4, 1.0)[1:]
    astray = np.eye(4)
    astray[1, 3] = 10.0  # where the standstill was believed to be until the car moved
    graph = VisualInertialGraph(VioParams(), T_BODY_CAMERA)
    frames = []
    for k, T in enumerate(truth):
        pc = transform_points(se3_inv(T @ T_BODY_CAMERA), points)
        frames.append(pc[:, :2] / pc[:, 2:])
        frame = FeatureFrame(k * 100_000_000, np.arange(n, dtype=np.int64), frames[-1])
        believed = {j: (astray if k < 8 else truth[j]).copy() for j in range(k + 1)}
        graph.observe(k, k * 0.1, frame, believed)
    assert graph.observations.size == n * len(truth) > 1024
    assert graph.n_landmarks > n // 2
    for j in range(graph.n_landmarks):
        track = next(t for t in graph.tracks.values() if t.landmark == j)
        i = next(i for i, t in graph.tracks.items() if t is track)
        assert np.allclose(graph.values.atPoint3(L(j)), points[i], atol=1e-6)
        views = graph.landmark_views[j]
        assert [k for k, _ in views] == list(range(len(views)))
        assert all(np.array_equal(xy, frames[k][i]) for k, xy in views)
