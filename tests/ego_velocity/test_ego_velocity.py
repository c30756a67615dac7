"""Doppler ego-velocity: static points define it, moving ones are flagged."""

from __future__ import annotations

import numpy as np
import pytest

from ego_velocity import RadarInputError, estimate_ego_velocity


def _scan(v_s: np.ndarray, n_static: int, movers: list[tuple[np.ndarray, int]], seed: int = 0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    pts, dynamic = [], []
    for velocity, count in [(np.zeros(3), n_static), *movers]:
        az = rng.uniform(-1.0, 1.0, count)
        el = rng.uniform(-0.25, 0.25, count)
        r = rng.uniform(5.0, 60.0, count)
        d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
        vr = d @ (velocity - v_s) + rng.normal(0, 0.03, count)  # + receding
        pts.append(np.column_stack([d * r[:, None], vr, np.zeros(count)]))
        dynamic += [bool(np.any(velocity))] * count
    return np.vstack(pts).astype(np.float32), np.array(dynamic)


def test_ego_velocity_of_a_mostly_static_scene() -> None:
    v_s = np.array([8.0, 0.3, -0.1])
    points, dynamic = _scan(v_s, 150, [(np.array([-10.0, 0.0, 0.0]), 40)])
    ego = estimate_ego_velocity(points)
    assert ego is not None
    assert np.allclose(ego.v_radar[:2], v_s[:2], atol=0.05)
    assert abs(ego.v_radar[2] - v_s[2]) < 0.3  # elevation is poorly spread
    assert np.mean(ego.dynamic == dynamic) > 0.95
    assert np.all(np.linalg.eigvalsh(ego.covariance) > 0)


def test_a_prior_keeps_ransac_off_a_large_moving_object() -> None:
    v_s = np.array([6.0, 0.0, 0.0])
    # a bus filling most of the scan, moving towards the sensor
    points, _ = _scan(v_s, 60, [(np.array([-9.0, 0.0, 0.0]), 140)], seed=1)
    wrong = estimate_ego_velocity(points)
    assert wrong is not None
    assert np.linalg.norm(wrong.v_radar - v_s) > 3.0  # the majority wins without a prior
    right = estimate_ego_velocity(points, prior=np.array([6.2, 0.0, 0.0]))
    assert right is not None
    assert np.allclose(right.v_radar[:2], v_s[:2], atol=0.1)


def test_too_few_points_give_none_and_bad_shapes_raise() -> None:
    points, _ = _scan(np.array([1.0, 0.0, 0.0]), 5, [])
    assert estimate_ego_velocity(points) is None
    with pytest.raises(RadarInputError, match="shape"):
        estimate_ego_velocity(np.zeros((10, 3)))
    nan = np.full((20, 5), np.nan, np.float32)
    assert estimate_ego_velocity(nan) is None
