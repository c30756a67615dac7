"""The VIO step-noise model (stage (b)'s W) on synthetic keyframes with known sensor coverage."""

from __future__ import annotations

import numpy as np

from odometry.fusion import fuse_positions
from odometry.pipeline.vio_steps import block_tridiagonal_inverse, step_kinds, vio_step_variance
from odometry.settings import OdometrySettings
from odometry.vio import DegradedInterval, VelocityMeasurement, VioTrajectory

SETTINGS = OdometrySettings()
DT_NS = 100_000_000


def _vio(seconds: float, blind: tuple[float, float] | None = None) -> VioTrajectory:
    """Keyframes at 10 Hz of a drive along x at 5 ± 2 m/s; camera blind inside ``blind`` (s)."""
    K = int(seconds * 10) + 1
    t = np.arange(K, dtype=np.int64) * DT_NS
    T = np.tile(np.eye(4), (K, 1, 1))
    T[:, 0, 3] = 5.0 * t / 1e9 + 5.0 * np.sin(0.4 * t / 1e9)
    degraded: tuple[DegradedInterval, ...] = ()
    if blind is not None:
        degraded = (DegradedInterval(int(blind[0] * 1e9), int(blind[1] * 1e9), "camera", "imu"),)
    return VioTrajectory(
        t_ns=t,
        T_world_body=T,
        velocity=np.tile([5.0, 0.0, 0.0], (K, 1)),
        accel_bias=np.zeros((K, 3)),
        gyro_bias=np.zeros((K, 3)),
        covariance=np.full((K, 6, 6), np.nan),
        degraded=degraded,
        init_mode="velocity",
    )


def _doppler(vio: VioTrajectory, sigma: float = 0.05) -> list[VelocityMeasurement]:
    return [
        VelocityMeasurement(int(t) + 3_000_000, np.array([5.0, 0, 0]), np.eye(3) * sigma**2)
        for t in vio.t_ns
    ]


def _w(vio: VioTrajectory, velocities: list[VelocityMeasurement] | None = None) -> np.ndarray:
    return vio_step_variance(
        vio,
        velocities or [],
        SETTINGS.vio,
        SETTINGS.vio_camera_step_sigma_m,
        SETTINGS.vio_scale_drift,
        SETTINGS.vio_accel_walk,
        SETTINGS.vio_step_variance_scale,
    )


def test_the_block_tridiagonal_inverse_matches_the_dense_one() -> None:
    rng = np.random.default_rng(3)
    K, n = 7, 6
    dense = np.zeros((K * n, K * n))
    for k in range(K):
        B = rng.normal(size=(n, n))
        dense[k * n : (k + 1) * n, k * n : (k + 1) * n] = B @ B.T + n * np.eye(n)
        if k < K - 1:
            C = 0.5 * rng.normal(size=(n, n))
            dense[k * n : (k + 1) * n, (k + 1) * n : (k + 2) * n] = C
            dense[(k + 1) * n : (k + 2) * n, k * n : (k + 1) * n] = C.T
    D = np.array([dense[k * n : (k + 1) * n, k * n : (k + 1) * n] for k in range(K)])
    A = np.array([dense[k * n : (k + 1) * n, (k + 1) * n : (k + 2) * n] for k in range(K - 1)])
    diag, cross = block_tridiagonal_inverse(D, A)
    inv = np.linalg.inv(dense)
    for k in range(K):
        np.testing.assert_allclose(
            diag[k], inv[k * n : (k + 1) * n, k * n : (k + 1) * n], atol=1e-12
        )
    for k in range(K - 1):
        block = inv[k * n : (k + 1) * n, (k + 1) * n : (k + 2) * n]
        np.testing.assert_allclose(cross[k], block, atol=1e-12)


def test_where_the_camera_sees_every_step_is_known_to_about_a_millimetre() -> None:
    vio = _vio(20.0)
    sigma = np.sqrt(_w(vio, _doppler(vio)))
    assert sigma.shape == (200, 3)
    assert np.all(sigma < 0.0015)
    assert np.all(sigma > 1e-4)
    # without a velocity measurement the camera's scale drifts: the along-track step is vaguer
    alone = np.sqrt(_w(vio))
    assert np.median(alone[:, 0]) > 3 * np.median(sigma[:, 0])
    np.testing.assert_allclose(alone[:, 1], sigma[:, 1], rtol=0.2)


def test_a_long_imu_only_blind_stretch_grows_towards_its_middle() -> None:
    vio = _vio(60.0, blind=(20.0, 50.0))
    w = _w(vio)
    kinds = step_kinds(vio, [])
    assert (kinds == "blind_imu").sum() == 302  # steps touching keyframes 200-500
    lateral = np.sqrt(w[:, 1])
    seen, middle, edge = lateral[kinds == "seen"].max(), lateral[349], lateral[202]
    assert middle > 5 * seen  # tens of seconds on a MEMS IMU
    assert middle > edge
    # the same stretch with Doppler velocities stays near the seen steps
    with_doppler = _w(vio, _doppler(vio))
    assert np.sqrt(with_doppler[349, 1]) < 0.2 * middle
    assert set(step_kinds(vio, _doppler(vio))) == {"seen", "blind_velocity"}


def test_a_single_dropped_frame_with_doppler_is_not_a_blind_stretch() -> None:
    vio = _vio(20.0, blind=(10.0, 10.0))  # one keyframe without features
    sigma = np.sqrt(_w(vio, _doppler(vio)))
    assert sigma[99:101].max() < 1.5 * np.median(sigma, axis=0).max()
    assert sigma[99:101].max() < 0.002


def _fuse(vio_pos: np.ndarray, inertial: np.ndarray, W: np.ndarray, net_sigma: float) -> np.ndarray:
    R = np.tile(np.eye(3) * net_sigma**2, (len(vio_pos), 1, 1))
    fused = fuse_positions(vio_pos, inertial, W[:, :, None] * np.eye(3), R, errors="random_walk")
    return fused.position


def _walk(
    rng: np.random.Generator, sigma: np.ndarray | float, shape: tuple[int, int]
) -> np.ndarray:
    steps = rng.normal(0.0, 1.0, shape) * sigma
    return np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def test_when_the_vio_is_good_everywhere_fused_is_the_vio() -> None:
    rng = np.random.default_rng(1)
    vio = _vio(20.0)
    W = _w(vio, _doppler(vio))
    truth = vio.positions.copy()
    vio_pos = truth + _walk(rng, np.sqrt(W), W.shape)
    inertial = truth + _walk(rng, 0.15, W.shape)  # a network at 15 cm per step
    fused = _fuse(vio_pos, inertial, W, 0.15)
    np.testing.assert_allclose(fused, vio_pos, atol=5e-4)


def test_with_honest_steps_fusion_keeps_the_vio_and_removes_a_blind_drift() -> None:
    rng = np.random.default_rng(0)
    vio = _vio(60.0, blind=(20.0, 50.0))
    W = _w(vio)
    truth = vio.positions.copy()
    vio_pos = truth + _walk(rng, np.sqrt(W), W.shape)  # the VIO's modelled error: it drifts
    net_sigma = 0.003  # blind, a 3 mm/step odometer is better than the IMU-only VIO
    inertial = truth + _walk(rng, net_sigma, W.shape)
    fused = _fuse(vio_pos, inertial, W, net_sigma)

    def step_err(p: np.ndarray, sel: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.diff(p - truth, axis=0)[sel] ** 2)))

    kinds = step_kinds(vio, [])
    seen, blind = kinds == "seen", kinds == "blind_imu"
    assert step_err(fused, seen) < 1.01 * step_err(vio_pos, seen)
    assert step_err(fused, blind) < 0.8 * step_err(vio_pos, blind)
    drift_vio = np.linalg.norm((vio_pos - truth)[500] - (vio_pos - truth)[200])
    drift_fused = np.linalg.norm((fused - truth)[500] - (fused - truth)[200])
    assert drift_fused < 0.8 * drift_vio
