"""Speed-dependent IMU vibration: off by default, zero mean, vanishes at rest, grows with speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.ids import sha256_file
from sim import ImuVibrationConfig, make_config, simulate_drive
from sim.config import ImuConfig
from sim.imu import sample_imu, vibration
from sim.trajectory import SplineTrajectory
from sim.world import build_scene
from visc.commands.sim import imu_fields

from .conftest import short_config


def _car(seconds: float = 25.0, seed: int = 2) -> SplineTrajectory:
    return build_scene(short_config("urban-car", seconds, seed), np.random.default_rng(seed)).ego


def test_a_plain_config_has_no_vibration_and_the_option_leaves_other_errors_unchanged() -> None:
    traj = _car()
    t = np.arange(0.0, 25.0, 0.01)
    assert ImuConfig().vibration is None
    plain = sample_imu(traj, t, ImuConfig(), np.random.default_rng(3))
    still = ImuVibrationConfig(wheel_accel_per_mps=0, road_accel_per_mps=0, road_gyro_per_mps=0)
    same = sample_imu(traj, t, ImuConfig(vibration=still), np.random.default_rng(3))
    assert np.array_equal(plain.accel, same.accel)
    assert np.array_equal(plain.gyro, same.gyro)
    shaken = sample_imu(
        traj, t, ImuConfig(vibration=ImuVibrationConfig()), np.random.default_rng(3)
    )
    assert np.array_equal(plain.accel_bias, shaken.accel_bias)
    assert not np.allclose(plain.accel, shaken.accel)


def test_vibration_vanishes_at_rest_and_grows_with_speed_with_zero_mean() -> None:
    traj = _car()
    t = np.arange(0.0, 25.0, 0.01)
    config = ImuVibrationConfig()
    accel, gyro = vibration(traj, t, 100, config, np.random.default_rng(0))
    speed = np.linalg.norm(traj.state(t).velocity, axis=1)
    rest, fast = speed < 0.01, speed > 0.8 * speed.max()
    assert rest.sum() > 50
    assert fast.sum() > 50
    assert np.abs(accel[rest]).max() < 2e-3  # m/s², below 1 cm/s
    assert np.abs(gyro[rest]).max() < 1e-4
    vertical_rms = np.sqrt(np.mean(accel[fast, 2] ** 2))
    expected = np.sqrt(
        (config.road_accel_per_mps**2 + config.wheel_accel_per_mps**2 / 2)
        * np.mean(speed[fast] ** 2)
    )
    assert 0.7 * expected < vertical_rms < 1.3 * expected
    assert abs(accel[fast, 2].mean()) < 0.1 * vertical_rms
    assert np.sqrt(np.mean(gyro[fast, :2] ** 2)) > 0
    assert np.abs(gyro[:, 2]).max() == 0.0


def test_wheel_order_frequency_is_speed_over_wheel_circumference() -> None:
    traj = _car()
    t = np.arange(0.0, 25.0, 0.01)
    config = ImuVibrationConfig(road_accel_per_mps=0.0, road_gyro_per_mps=0.0)
    accel, _ = vibration(traj, t, 100, config, np.random.default_rng(0))
    speed = np.linalg.norm(traj.state(t).velocity, axis=1)
    fast = np.flatnonzero(speed > 0.9 * speed.max())
    seg = slice(fast[0], fast[0] + min(len(fast), 400))
    z = accel[seg, 2] / speed[seg]
    crossings = np.count_nonzero(np.diff(np.sign(z)) > 0)
    cycles = np.sum(speed[seg] * 0.01) / (2 * np.pi * config.wheel_radius_m)
    assert abs(crossings - cycles) <= 1.5


def test_vibration_is_a_field_of_the_simulator_config_that_round_trips() -> None:
    config = make_config(scenario="urban-car", seconds=1.0, imu=imu_fields(100, True))
    assert config.imu.vibration == ImuVibrationConfig()
    again = make_config(**config.model_dump(mode="json"))
    assert again == config
    assert make_config(scenario="urban-car", seconds=1.0, imu=imu_fields(100, False)) == (
        make_config(scenario="urban-car", seconds=1.0)
    )


def test_default_drive_is_unchanged_and_vibration_changes_only_the_imu_stream(
    tmp_path: Path,
) -> None:
    def drive(name: str, **imu: object) -> list[str]:  # 3 s: the car moves after 2 s
        r = simulate_drive(
            short_config(seconds=3.0, seed=8, depth={"enabled": False}, imu=imu), tmp_path / name
        )
        return [sha256_file(r.mcap), sha256_file(r.truth)]

    default = drive("default")
    assert drive("explicit-off", vibration=None) == default
    mcap, truth = drive("vibrating", vibration={})
    assert truth == default[1]  # the truth (biases included) draws before the vibration
    assert mcap != default[0]
