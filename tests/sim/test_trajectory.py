"""Ego trajectories are physically plausible and the IMU is exactly consistent with them."""

from __future__ import annotations

import numpy as np
import pytest

from shared.geometry import rotation_angle, so3_exp
from sim.config import ImuConfig
from sim.imu import exact_imu, sample_imu
from sim.trajectory import KinematicState, SplineTrajectory
from sim.world import build_scene

from .conftest import short_config

G = 9.81


def _trajectory(scenario: str, seconds: float = 25.0, seed: int = 2) -> SplineTrajectory:
    return build_scene(short_config(scenario, seconds, seed), np.random.default_rng(seed)).ego


def _integrate(
    traj: SplineTrajectory, rate: float, seconds: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, KinematicState]:
    """Strapdown integration of the noise-free IMU from the true initial state."""
    t = np.arange(0.0, seconds + 1e-9, 1.0 / rate)
    accel, gyro = exact_imu(traj, t, G)
    s0 = traj.state(t[:1])
    p, v, R = s0.position[0].copy(), s0.velocity[0].copy(), s0.rotation[0].copy()
    g = np.array([0.0, 0.0, -G])
    dt = 1.0 / rate
    for k in range(len(t) - 1):
        R1 = R @ so3_exp(0.5 * (gyro[k] + gyro[k + 1]) * dt)
        a0, a1 = R @ accel[k] + g, R1 @ accel[k + 1] + g
        p = p + v * dt + (2 * a0 + a1) * dt * dt / 6
        v = v + 0.5 * (a0 + a1) * dt
        R = R1
    return p, v, R, traj.state(t[-1:])


@pytest.mark.parametrize("scenario", ["urban-car", "campus-drone"])
def test_noise_free_imu_integrates_back_to_the_true_trajectory(scenario: str) -> None:
    traj = _trajectory(scenario)
    p, v, R, true = _integrate(traj, 100.0, 20.0)
    travelled = np.linalg.norm(
        np.diff(traj.state(np.arange(0, 20, 0.1)).position, axis=0), axis=1
    ).sum()
    assert travelled > 15.0  # it really moved
    assert np.linalg.norm(p - true.position[0]) < 0.01  # 1 cm after 20 s
    assert np.linalg.norm(v - true.velocity[0]) < 2e-3
    assert np.rad2deg(rotation_angle(R.T @ true.rotation[0])) < 0.01


def test_integration_error_shrinks_with_rate_like_a_second_order_scheme() -> None:
    """An IMU inconsistent with the poses would leave an error floor; here it converges."""
    traj = _trajectory("urban-car")
    errors = []
    for rate in (50.0, 200.0):
        p, _, _, true = _integrate(traj, rate, 12.0)
        errors.append(np.linalg.norm(p - true.position[0]))
    assert errors[1] < errors[0] / 4  # 4x the rate: ~16x smaller for smooth signals
    assert errors[1] < 1e-4


def test_velocity_and_acceleration_are_the_derivatives_of_the_pose() -> None:
    traj = _trajectory("campus-drone")
    t = np.linspace(1.0, 20.0, 400)
    h = 1e-4
    s, sp, sm = traj.state(t), traj.state(t + h), traj.state(t - h)
    np.testing.assert_allclose((sp.position - sm.position) / (2 * h), s.velocity, atol=1e-6)
    np.testing.assert_allclose((sp.velocity - sm.velocity) / (2 * h), s.acceleration, atol=1e-5)
    dR = np.einsum("nji,njk->nik", s.rotation, (sp.rotation - sm.rotation) / (2 * h))
    omega = np.stack([dR[:, 2, 1], dR[:, 0, 2], dR[:, 1, 0]], -1)  # vee(R^T dR/dt)
    np.testing.assert_allclose(omega, s.omega_body, atol=1e-6)


def test_car_motion_stays_within_speed_acceleration_and_jerk_bounds() -> None:
    traj = _trajectory("urban-car", 60.0, seed=4)
    t = np.arange(0.0, 60.0, 0.01)
    s = traj.state(t)
    speed = np.linalg.norm(s.velocity, axis=1)
    assert speed.max() <= 15.0
    assert speed[: int(1.5 / 0.01)].max() < 1e-9  # starts at rest
    assert (speed < 0.01).sum() > 100  # stops somewhere
    assert np.abs(s.velocity[:, 2]).max() < 1e-12  # planar
    a = np.linalg.norm(s.acceleration, axis=1)
    assert a.max() < 4.5  # braking <= 3 m/s², lateral <= ~2.5 m/s²
    jerk = np.linalg.norm(np.diff(s.acceleration, axis=0), axis=1) / 0.01
    assert np.percentile(jerk, 99.9) < 6.0
    yaw_rate = s.omega_body[:, 2]
    moving = speed > 1.0
    curvature = np.abs(yaw_rate[moving]) / speed[moving]
    assert curvature.max() < 1.0 / 7.0  # tightest turn radius 7.5 m
    heading = np.arctan2(s.velocity[moving, 1], s.velocity[moving, 0])
    yaw_err = np.angle(np.exp(1j * (heading - s.euler[moving, 0])))
    assert np.abs(yaw_err).max() < 1e-9  # no side slip
    assert np.abs(np.rad2deg(s.euler[:, 1:])).max() < 3.0  # small pitch and roll


def test_drone_moves_in_six_degrees_of_freedom_and_tilts_with_its_acceleration() -> None:
    traj = _trajectory("campus-drone", 40.0)
    s = traj.state(np.arange(0.0, 40.0, 0.01))
    assert np.ptp(s.position[:, 2]) > 0.3  # climbs and descends
    assert s.position[:, 2].min() > 2.0
    assert s.position[:, 2].max() < 3.6
    assert np.abs(s.omega_body).max(0).min() > 0.02  # rotates about every axis
    f = np.einsum("nji,nj->ni", s.rotation, s.acceleration + np.array([0.0, 0.0, G]))
    np.testing.assert_allclose(f[:, :2], 0.0, atol=1e-4)  # thrust along body z only


def test_noisy_imu_has_the_configured_white_noise_and_bias_walk() -> None:
    traj = _trajectory("urban-car", 30.0)
    t = np.arange(0.0, 30.0, 0.01)
    config = ImuConfig()
    samples = sample_imu(traj, t, config, np.random.default_rng(1))
    accel, gyro = exact_imu(traj, t, G)
    noise_a = samples.accel - accel - samples.accel_bias
    noise_g = samples.gyro - gyro - samples.gyro_bias
    np.testing.assert_allclose(noise_a.std(0), config.accel_noise_density * 10.0, rtol=0.05)
    np.testing.assert_allclose(noise_g.std(0), config.gyro_noise_density * 10.0, rtol=0.05)
    steps = np.diff(samples.gyro_bias, axis=0)
    np.testing.assert_allclose(steps.std(0), config.gyro_bias_random_walk * 0.1, rtol=0.05)
    exact = sample_imu(traj, t, ImuConfig(noise_free=True), np.random.default_rng(1))
    np.testing.assert_array_equal(exact.accel, accel)
