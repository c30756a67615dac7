"""Two-stage fusion on synthetic inputs whose drift is known."""

from __future__ import annotations

import numpy as np
import pytest

from odometry.fusion import FusionInputError, fuse_inertial, fuse_positions, match_covariances
from odometry.odometer import fit_variance_scale
from tests.labeler.synthetic import car_motion, make_drive


def _truth(seconds: float = 30.0) -> np.ndarray:
    t = np.linspace(0.0, seconds, int(seconds * 10) + 1)
    return np.stack([8.0 * t, 20.0 * np.sin(0.1 * t), 0.5 * np.sin(0.3 * t)], -1)


def test_kalman_fusion_removes_a_known_vio_drift() -> None:
    truth = _truth()
    K = len(truth)
    rng = np.random.default_rng(0)
    # VIO: smooth increments with a 2 % scale drift; inertial: drift-free but noisy positions
    vio = truth[0] + 1.02 * (truth - truth[0]) + rng.normal(0, 0.002, truth.shape)
    inertial = truth + rng.normal(0, 0.3, truth.shape)
    W = np.tile(np.eye(3) * 0.02**2, (K - 1, 1, 1))  # the drift per step, as a random walk
    R = np.tile(np.eye(3) * 0.3**2, (K, 1, 1))
    fused = fuse_positions(vio, inertial, W, R)
    vio_err = np.linalg.norm(vio - truth, axis=1)
    fused_err = np.linalg.norm(fused.position - truth, axis=1)
    assert vio_err[-1] > 4.0  # 2 % of ~240 m
    assert fused_err[-1] < 0.1 * vio_err[-1]
    assert fused_err.max() < 0.5
    # short-term motion still comes from the VIO: increments stay smooth
    inc_err = np.linalg.norm(np.diff(fused.position - truth, axis=0), axis=1)
    assert np.median(inc_err) < 0.05
    assert np.all(np.linalg.eigvalsh(fused.covariance[1:]) > 0)


def test_kalman_fusion_follows_the_vio_where_the_inertial_position_is_vague() -> None:
    truth = _truth(5.0)
    K = len(truth)
    vio = truth + 0.01
    inertial = truth + 5.0
    W = np.tile(np.eye(3) * 0.003**2, (K - 1, 1, 1))
    R = np.tile(np.eye(3) * 1e6, (K, 1, 1))
    fused = fuse_positions(vio, inertial, W, R)
    assert np.allclose(fused.position, vio, atol=1e-3)


def test_random_walk_inertial_errors_do_not_leak_into_the_fused_increments() -> None:
    truth = _truth(30.0)
    K = len(truth)
    rng = np.random.default_rng(1)
    vio = truth + np.cumsum(rng.normal(0, 0.002, truth.shape), axis=0)  # mm per step
    # dead-reckoned inertial positions: 5 cm per step, summed
    inertial = truth + np.cumsum(rng.normal(0, 0.05, truth.shape), axis=0)
    W = np.tile(np.eye(3) * 0.002**2, (K - 1, 1, 1))
    step = np.tile(np.eye(3) * 0.05**2, (K, 1, 1))

    def step_error(fused: np.ndarray) -> float:
        return float(np.mean(np.linalg.norm(np.diff(fused - truth, axis=0), axis=1)))

    white = fuse_positions(vio, inertial, W, np.cumsum(step, axis=0))
    walk = fuse_positions(vio, inertial, W, step, errors="random_walk")
    vio_step = step_error(vio)
    assert step_error(walk.position) < 1.05 * vio_step  # it follows the far better VIO
    assert step_error(white.position) > step_error(walk.position)  # white noise leaks drift
    # equal weights: the mean of the two increments
    equal = fuse_positions(vio, inertial, step[1:], step, errors="random_walk")
    assert np.allclose(equal.position, (vio + inertial) / 2 + (vio[0] - inertial[0]) / 2)
    with pytest.raises(FusionInputError, match="errors="):
        fuse_positions(vio, inertial, W, step, errors="other")


def test_stage_a_recovers_positions_from_exact_translations_and_imu() -> None:
    drive = make_drive(car_motion(3), seconds=8.0, imu_hz=200, camera_hz=10)
    T = drive.gt_poses
    K = len(T)
    translation = np.diff(T[:, :3, 3], axis=0)
    covariance = np.tile(np.eye(3) * 0.05**2, (K - 1, 1, 1))
    zeros = np.zeros((K, 3))
    track = fuse_inertial(
        drive.imu, drive.gt_t_ns, T, drive.gt_v[0], zeros, zeros, translation, covariance
    )
    assert np.abs(track.position - T[:, :3, 3]).max() < 0.02
    assert np.abs(track.velocity - drive.gt_v).max() < 0.05


def test_stage_a_uses_imu_to_reject_a_biased_network() -> None:
    drive = make_drive(car_motion(4), seconds=8.0, imu_hz=200, camera_hz=10)
    T = drive.gt_poses
    K = len(T)
    # a network that overestimates every translation by 10 %, with a large stated uncertainty
    translation = 1.1 * np.diff(T[:, :3, 3], axis=0)
    covariance = np.tile(np.eye(3) * 0.5**2, (K - 1, 1, 1))
    zeros = np.zeros((K, 3))
    track = fuse_inertial(
        drive.imu, drive.gt_t_ns, T, drive.gt_v[0], zeros, zeros, translation, covariance
    )
    chained = T[0, :3, 3] + np.concatenate([np.zeros((1, 3)), np.cumsum(translation, 0)])
    err_fused = np.linalg.norm(track.position[-1] - T[-1, :3, 3])
    err_chained = np.linalg.norm(chained[-1] - T[-1, :3, 3])
    assert err_fused < 0.2 * err_chained


def test_mismatched_inputs_are_errors() -> None:
    with pytest.raises(FusionInputError):
        fuse_positions(np.zeros((5, 3)), np.zeros((4, 3)), np.zeros((4, 3, 3)), np.zeros((5, 3, 3)))
    drive = make_drive(car_motion(0), seconds=1.0)
    with pytest.raises(FusionInputError):
        fuse_inertial(
            drive.imu,
            drive.gt_t_ns,
            drive.gt_poses,
            np.zeros(3),
            np.zeros((len(drive.gt_t_ns), 3)),
            np.zeros((len(drive.gt_t_ns), 3)),
            np.zeros((2, 3)),
            np.zeros((2, 3, 3)),
        )


@pytest.mark.parametrize("errors", ["independent", "random_walk"])
def test_a_calibrated_overconfident_odometer_does_not_make_the_vio_worse(errors: str) -> None:
    truth = _truth(60.0)
    K = len(truth)
    rng = np.random.default_rng(7)
    sigma_vio, sigma_net, claimed = 0.003, 0.15, 0.01  # m per 0.1 s step; the net claims 1 cm

    def drive() -> tuple[np.ndarray, np.ndarray]:
        vio = truth + np.cumsum(rng.normal(0, sigma_vio, truth.shape), axis=0)
        net_steps = np.diff(truth, axis=0) + rng.normal(0, sigma_net, (K - 1, 3))
        return vio, net_steps

    # calibration drive: the network's translations against the VIO's
    vio_cal, net_cal = drive()
    scale = fit_variance_scale(net_cal - np.diff(vio_cal, axis=0), np.full((K - 1, 3), claimed**2))
    assert np.allclose(scale, (sigma_net**2 + 2 * sigma_vio**2) / claimed**2, rtol=0.15)

    # held-out drive: the dead-reckoned network positions fused with the VIO
    vio, net_steps = drive()
    inertial = truth[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(net_steps, axis=0)])
    W = np.tile(np.eye(3) * sigma_vio**2, (K - 1, 1, 1))

    def fused_rte(variance: np.ndarray) -> float:
        gamma = np.tile(np.diag(variance), (K, 1, 1))
        R = gamma if errors == "random_walk" else np.cumsum(gamma, axis=0)
        fused = fuse_positions(vio, inertial, W, R, errors=errors).position
        return float(np.mean(np.linalg.norm(np.diff(fused - truth, axis=0), axis=1)))

    vio_rte = float(np.mean(np.linalg.norm(np.diff(vio - truth, axis=0), axis=1)))
    overconfident = fused_rte(np.full(3, claimed**2))
    calibrated = fused_rte(claimed**2 * scale)
    assert overconfident > 1.3 * vio_rte  # the test has teeth: uncalibrated, fusion hurts
    if errors == "random_walk":
        assert calibrated < 1.02 * vio_rte  # calibrated, it is the VIO within noise
    else:  # white-noise inertial errors leak a little of the random walk even when calibrated
        assert calibrated < 1.1 * vio_rte


def _matched_inputs(
    rng: np.random.Generator, vio_sigma: np.ndarray, net_sigma: float, net_claims: float
) -> tuple[np.ndarray, ...]:
    truth = _truth(60.0)
    steps = len(truth) - 1
    vio = truth + np.concatenate(
        [np.zeros((1, 3)), np.cumsum(rng.normal(0, 1, (steps, 3)) * vio_sigma[:, None], 0)]
    )
    inertial = truth + np.concatenate(
        [np.zeros((1, 3)), np.cumsum(rng.normal(0, net_sigma, (steps, 3)), 0)]
    )
    W = (vio_sigma**2)[:, None, None] * np.eye(3)
    R = np.tile(np.eye(3) * net_claims**2, (steps, 1, 1))
    return vio, inertial, W, R


def test_covariance_matching_leaves_honest_inputs_alone_and_catches_an_overconfident_network() -> (
    None
):
    rng = np.random.default_rng(4)
    vio_sigma = np.full(600, 0.001)
    blind = np.zeros(600, bool)
    vio, inertial, W, R = _matched_inputs(rng, vio_sigma, 0.05, 0.05)
    W2, R2, k = match_covariances(vio, inertial, W, R, blind)
    np.testing.assert_allclose(k, 1.0, atol=0.15)
    np.testing.assert_array_equal(W2, W)
    vio, inertial, W, R = _matched_inputs(rng, vio_sigma, 0.15, 0.05)  # claims 3x too little
    _, R2, k = match_covariances(vio, inertial, W, R, blind)
    np.testing.assert_allclose(k, 9.0, rtol=0.2)  # 0.15² / 0.05²
    # against a 1 mm VIO a 15 cm network would carry under 1 % of the weight: left out
    assert np.all(R2[:, 0, 0] > 1.0)


def test_covariance_matching_rescales_the_vio_steps_of_a_blind_stretch() -> None:
    rng = np.random.default_rng(5)
    blind = np.zeros(600, bool)
    blind[200:500] = True
    vio_sigma = np.where(blind, 0.02, 0.001)  # the VIO's real error
    vio, inertial, W, R = _matched_inputs(rng, vio_sigma, 0.02, 0.02)
    W_claimed = W.copy()
    W_claimed[blind] *= 25.0  # the model said 10 cm per blind step
    W2, _, _ = match_covariances(vio, inertial, W_claimed, R, blind)
    matched = np.sqrt(W2[blind, 0, 0])  # from 10 cm towards the real 2 cm, never above it
    assert np.all((matched > 0.01) & (matched < 0.022))
    np.testing.assert_array_equal(W2[~blind], W[~blind])
    # fused with the matched W, the blind stretch is better than either input alone
    fused = fuse_positions(
        vio, inertial, W2, np.concatenate([np.eye(3)[None], R]), errors="random_walk"
    ).position
    truth = _truth(60.0)

    def blind_err(p: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.diff(p - truth, axis=0)[blind] ** 2)))

    assert blind_err(fused) < 0.8 * min(blind_err(vio), blind_err(inertial))


def test_covariance_matching_leaves_steps_where_the_network_carries_under_min_share() -> None:
    rng = np.random.default_rng(6)
    vio_sigma = np.full(600, 0.01)  # a 1 cm VIO against an honest 4 cm network: share ≈ 6 %
    blind = np.zeros(600, bool)
    vio, inertial, W, R = _matched_inputs(rng, vio_sigma, 0.04, 0.04)
    _, R_default, _ = match_covariances(vio, inertial, W, R, blind)
    assert np.all(R_default[:, 0, 0] > 1.0)  # the default (10 %) leaves every step to the VIO
    _, R_low, _ = match_covariances(vio, inertial, W, R, blind, min_share=0.01)
    kept = R_low[:, 0, 0] < 1.0
    assert kept.mean() > 0.9  # at 1 % the network is kept on the steps its 3 σ gate passes
    fused = fuse_positions(
        vio, inertial, W, np.concatenate([np.eye(3)[None], R_default]), errors="random_walk"
    ).position
    np.testing.assert_allclose(np.diff(fused, axis=0), np.diff(vio, axis=0), atol=1e-6)
