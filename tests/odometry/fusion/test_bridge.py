"""Stage (b) for a causal VIO: IMU-bridged steps anchored to the VIO's positions."""

from __future__ import annotations

import numpy as np
import pytest

from odometry.fusion import FusionInputError, bridged_steps, fuse_bridged
from tests.labeler.synthetic import car_motion, make_drive


def _truth(seconds: float = 60.0) -> np.ndarray:
    t = np.linspace(0.0, seconds, int(seconds * 10) + 1)
    return np.stack([8.0 * t, 20.0 * np.sin(0.1 * t), 0.5 * np.sin(0.3 * t)], -1)


def _step_error(positions: np.ndarray, truth: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(np.diff(positions - truth, axis=0), axis=1)))


def test_bridged_steps_from_the_true_state_are_the_true_increments() -> None:
    drive = make_drive(car_motion(3), seconds=8.0, imu_hz=200, camera_hz=10)
    T = drive.gt_poses
    zeros = np.zeros((len(T), 3))
    steps, dt = bridged_steps(drive.imu, drive.gt_t_ns, T, drive.gt_v, zeros, zeros)
    truth = np.diff(T[:, :3, 3], axis=0)
    assert np.allclose(dt, np.diff(drive.gt_t_ns) / 1e9)
    assert np.abs(steps - truth).max() < 2e-3  # metres per 0.1 s step at up to ~10 m/s
    # a velocity 0.5 m/s off moves each step by 0.5 m/s × dt, no more
    off = bridged_steps(
        drive.imu, drive.gt_t_ns, T, drive.gt_v + np.array([0.5, 0, 0]), zeros, zeros
    )[0]
    assert np.allclose(off[:, 0] - steps[:, 0], 0.5 * dt)


def test_the_jumps_of_a_causal_vio_are_bridged_and_its_positions_still_anchor() -> None:
    truth = _truth()
    K = len(truth)
    rng = np.random.default_rng(0)
    # a causal VIO: millimetre steps, but one in ten steps a window re-solve jumps 5-20 cm
    jumps = rng.normal(0, 0.1, truth.shape) * (rng.random((K, 1)) < 0.1)
    vio = truth + np.cumsum(jumps + rng.normal(0, 0.001, truth.shape), axis=0)
    # bridged steps: 2 mm noise and a slowly drifting velocity error (10 cm/s after a minute)
    drift = np.linspace(0, 0.1, K - 1)[:, None] * 0.1 * np.array([1.0, -0.5, 0.0])
    bridged = np.diff(truth, axis=0) + drift + rng.normal(0, 0.002, (K - 1, 3))
    none = np.full((K - 1, 3), np.inf)
    track, var = fuse_bridged(vio, bridged, np.full((K - 1, 3), 0.002**2), none, none, 0.2)
    assert _step_error(track.position, truth) < 0.4 * _step_error(vio, truth)
    assert np.allclose(var, 0.002**2)
    # over a minute the bridged steps alone would drift (3.4 m here); the VIO's positions hold
    # the fused track to them (forward only, it lags a growing velocity error: 1.23 m at most
    # here, against 1.0 with the backward pass)
    chained = truth[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(bridged, 0)])
    assert np.linalg.norm(chained[-1] - truth[-1]) > 2.0
    assert np.abs(track.position - vio).max() < 1.5
    smoothed, _ = fuse_bridged(
        vio, bridged, np.full((K - 1, 3), 0.002**2), none, none, 0.2, smooth=True
    )
    assert np.abs(smoothed.position - vio).max() < 1.0


def test_a_network_is_averaged_in_where_it_agrees_and_left_out_where_it_does_not() -> None:
    truth = _truth(10.0)
    K = len(truth)
    exact = np.diff(truth, axis=0)
    bridged = exact + 0.004  # 4 mm off on every axis, sigma 4 mm
    bridged_var = np.full((K - 1, 3), 0.004**2)
    sure = np.full((K - 1, 3), 0.001**2)
    # a network as sure as 1 mm and right: the fused steps move most of the way to it
    track, var = fuse_bridged(truth, bridged, bridged_var, exact, sure, 1e3)
    assert np.abs(np.diff(track.position, axis=0) - exact).max() < 0.001
    assert (var < 0.001**2).all()
    # the same network, 1 m off on x every step: x is left out, y and z still use it
    wrong = exact + np.array([1.0, 0.0, 0.0])
    track, var = fuse_bridged(truth, bridged, bridged_var, wrong, sure, 1e3)
    steps = np.diff(track.position, axis=0)
    assert np.allclose(steps[:, 0], bridged[:, 0], atol=1e-4)
    assert np.abs(steps[:, 1:] - exact[:, 1:]).max() < 0.001
    assert np.allclose(var[:, 0], 0.004**2)


def test_bridged_fusion_refuses_mismatched_or_non_positive_inputs() -> None:
    p, s = np.zeros((5, 3)), np.zeros((4, 3))
    ones = np.ones((4, 3))
    with pytest.raises(FusionInputError, match="shapes"):
        fuse_bridged(p, np.zeros((3, 3)), ones, s, ones, 0.1)
    with pytest.raises(FusionInputError, match="positive"):
        fuse_bridged(p, s, np.zeros((4, 3)), s, ones, 0.1)
    with pytest.raises(FusionInputError, match="positive"):
        fuse_bridged(p, s, ones, s, ones, 0.0)
    drive = make_drive(car_motion(0), seconds=1.0)
    zeros = np.zeros((len(drive.gt_t_ns), 3))
    with pytest.raises(FusionInputError, match="keyframes"):
        bridged_steps(drive.imu, drive.gt_t_ns, drive.gt_poses, zeros[:-1], zeros, zeros)


def _jumpy_vio(seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth, a causal VIO's jumpy positions and noisy bridged increments over 20 s."""
    truth = _truth(20.0)
    K = len(truth)
    rng = np.random.default_rng(seed)
    jumps = rng.normal(0, 0.1, truth.shape) * (rng.random((K, 1)) < 0.1)
    vio = truth + np.cumsum(jumps + rng.normal(0, 0.001, truth.shape), axis=0)
    bridged = np.diff(truth, axis=0) + rng.normal(0, 0.002, (K - 1, 3))
    return truth, vio, bridged


def test_each_fused_position_is_unchanged_when_later_data_is_appended() -> None:
    _, vio, bridged = _jumpy_vio()
    K = len(vio)
    var = np.full((K - 1, 3), 0.002**2)
    net = bridged + 0.001  # a network that agrees: averaged in, so it takes part too
    full, full_var = fuse_bridged(vio, bridged, var, net, var, 0.2)
    for n in (2, 17, K // 2, K - 1):
        head, head_var = fuse_bridged(
            vio[:n], bridged[: n - 1], var[: n - 1], net[: n - 1], var[: n - 1], 0.2
        )
        assert np.array_equal(head.position, full.position[:n])
        assert np.array_equal(head.covariance, full.covariance[:n])
        assert np.array_equal(head_var, full_var[: n - 1])


def test_the_smoothed_variant_uses_later_data_and_the_default_does_not() -> None:
    truth, vio, bridged = _jumpy_vio(2)
    K = len(vio)
    var, none = np.full((K - 1, 3), 0.002**2), np.full((K - 1, 3), np.inf)
    causal, _ = fuse_bridged(vio, bridged, var, none, none, 0.2)
    smoothed, _ = fuse_bridged(vio, bridged, var, none, none, 0.2, smooth=True)
    # the last position has no later data: both agree there, and only there
    assert np.allclose(causal.position[-1], smoothed.position[-1])
    assert np.abs(causal.position[:-10] - smoothed.position[:-10]).max() > 1e-3
    head, _ = fuse_bridged(
        vio[:100], bridged[:99], var[:99], none[:99], none[:99], 0.2, smooth=True
    )
    assert np.abs(head.position - smoothed.position[:100]).max() > 1e-3
    # forward only, it still bridges the jumps: its steps far nearer the truth's than the VIO's
    assert _step_error(causal.position, truth) < 0.4 * _step_error(vio, truth)
