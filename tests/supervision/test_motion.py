"""Doppler consistency and radius clustering on synthetic clouds."""

from __future__ import annotations

import numpy as np

from supervision.motion import confirm, doppler_residual, radius_clusters, robust_threshold


def test_static_points_have_zero_doppler_residual_and_a_receding_mover_a_positive_one() -> None:
    v_radar = np.array([5.0, 0.0, 0.0])  # driving forward at 5 m/s
    xyz = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [10.0, 10.0, 0.0]])
    static_vr = -(xyz / np.linalg.norm(xyz, axis=1)[:, None]) @ v_radar
    assert static_vr[0] == -5.0  # approaching a static wall ahead: negative (+ = receding)
    np.testing.assert_allclose(doppler_residual(xyz, static_vr, v_radar), 0.0, atol=1e-12)
    moving = static_vr + np.array([3.0, 0.0, 0.0])
    assert doppler_residual(xyz, moving, v_radar)[0] == 3.0


def test_threshold_is_robust_to_outliers_and_has_a_floor() -> None:
    rng = np.random.default_rng(1)
    r = np.concatenate([rng.normal(0, 0.05, 200), np.full(20, 8.0)])
    tau = robust_threshold(r, 4.0, 0.01, 5.0)
    assert 0.1 < tau < 0.4
    assert robust_threshold(np.zeros(10), 4.0, 0.3, 1.0) == 0.3
    mostly_movers = np.concatenate([rng.normal(0, 0.05, 40), np.full(60, 8.0)])
    assert robust_threshold(mostly_movers, 4.0, 0.3, 1.0) == 1.0  # the cap keeps movers dynamic


def test_radius_clusters_and_confirmation_drop_isolated_candidates() -> None:
    xyz = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [20.0, 0, 0], [40.0, 0, 0]])
    labels = radius_clusters(xyz, 1.5)
    assert labels[0] == labels[1] == labels[2]
    assert len(set(labels.tolist())) == 3
    cand = np.array([True, True, False, True, False])
    assert confirm(cand, xyz, 1.5, 2).tolist() == [True, True, False, False, False]
