"""The radar-IMU offset from changes of the Doppler ego-velocity against the IMU's own."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from odometry.timing import TimeOffsetInputError, estimate_radar_offset
from odometry.timing.radar import SYSTEMATIC_STD_NS, scan_pairs
from shared.geometry import euler_zyx_to_rot
from tests.odometry.timing.synthetic import accelerating, cruising, moving_imu, radar_scans, vio

T_BODY_RADAR = np.eye(4)
T_BODY_RADAR[:3, :3] = euler_zyx_to_rot(0.3, 0.05, 0.0)
T_BODY_RADAR[:3, 3] = [2.0, 0.2, 0.5]
SECONDS = 21.0
MOVING = moving_imu(accelerating, SECONDS)


@pytest.mark.parametrize("offset_ms", [-48.0, 0.0, 31.0])
def test_an_accelerating_rig_gives_its_offset_within_half_a_millisecond(offset_ms: float) -> None:
    offset_ns = round(offset_ms * 1e6)
    t, egos = radar_scans(accelerating, 20.0, T_BODY_RADAR, offset_ns)
    est = estimate_radar_offset(t, egos, vio(accelerating, SECONDS), MOVING, T_BODY_RADAR)
    assert est.observable, est.reason
    assert abs(est.offset_ns - offset_ns) < 0.5e6
    assert est.std_ns >= SYSTEMATIC_STD_NS
    assert est.samples > 500  # scan pairs; the missing scans are skipped


def test_the_vio_velocity_is_not_the_reference_so_its_drift_does_not_move_the_estimate() -> None:
    # 4 cm/s of forward velocity error drifting over 14 s, as the Doppler-free VIO's does on the
    # development drives (with its velocity as the reference, this drift was refused)
    t, egos = radar_scans(accelerating, 20.0, T_BODY_RADAR, 30_000_000)
    clean = vio(accelerating, SECONDS)
    k_s = (clean.t_ns - clean.t_ns[0]) * 1e-9
    drift = np.zeros_like(clean.velocity)
    drift[:, 0] = 0.04 * np.sin(2 * np.pi * 0.07 * k_s)
    drifting = replace(clean, velocity=clean.velocity + drift)
    est = estimate_radar_offset(t, egos, drifting, MOVING, T_BODY_RADAR)
    assert est.observable, est.reason
    assert abs(est.offset_ns - 30_000_000) < 0.5e6


def test_a_slowly_drifting_tilt_and_accelerometer_bias_of_the_vio_are_profiled_out() -> None:
    # the VIO's attitude off by a pitch drifting up to 3 mrad (0.03 m/s² of gravity leaking into
    # the forward axis) and its accelerometer bias off by 0.02 m/s²
    t, egos = radar_scans(accelerating, 20.0, T_BODY_RADAR, -20_000_000)
    clean = vio(accelerating, SECONDS)
    k_s = (clean.t_ns - clean.t_ns[0]) * 1e-9
    poses = clean.T_world_body.copy()
    poses[:, :3, :3] = euler_zyx_to_rot(0 * k_s, 3e-3 * np.sin(2 * np.pi * k_s / 30.0), 0 * k_s)
    bias = clean.accel_bias + np.array([0.02, 0.0, 0.0])
    tilted = replace(clean, T_world_body=poses, accel_bias=bias)
    est = estimate_radar_offset(t, egos, tilted, MOVING, T_BODY_RADAR)
    assert est.observable, est.reason
    assert abs(est.offset_ns + 20_000_000) < 1e6


def test_a_constant_velocity_cannot_tell_the_offset() -> None:
    t, egos = radar_scans(cruising, 20.0, T_BODY_RADAR, 30_000_000)
    est = estimate_radar_offset(
        t, egos, vio(cruising, SECONDS), moving_imu(cruising, SECONDS), T_BODY_RADAR
    )
    assert not est.observable
    assert est.applied_ns() == 0
    assert est.excitation < 0.02  # only the accelerometer's noise


def test_an_offset_beyond_the_bound_is_refused() -> None:
    t, egos = radar_scans(accelerating, 20.0, T_BODY_RADAR, 45_000_000)
    est = estimate_radar_offset(t, egos, vio(accelerating, SECONDS), MOVING, T_BODY_RADAR, 20e6)
    assert not est.observable
    assert "bound" in est.reason


def test_a_short_log_has_too_few_scan_pairs() -> None:
    t, egos = radar_scans(accelerating, 2.0, T_BODY_RADAR, 0)
    est = estimate_radar_offset(t, egos, vio(accelerating, 3.0), MOVING, T_BODY_RADAR)
    assert not est.observable
    assert "scan pairs" in est.reason


def test_mismatched_scans_are_an_input_error() -> None:
    t, egos = radar_scans(accelerating, 5.0, T_BODY_RADAR, 0)
    with pytest.raises(TimeOffsetInputError, match="ego-velocities"):
        estimate_radar_offset(t[:-1], egos, vio(accelerating, 6.0), MOVING, T_BODY_RADAR)


def test_scan_pairs_match_each_lag_within_fifty_milliseconds() -> None:
    s = np.array([0.0, 0.1, 0.52, 1.0, 1.3, 2.04])
    first, second = scan_pairs(s, (0.5, 1.0))
    pairs = set(zip(first.tolist(), second.tolist(), strict=True))
    assert pairs == {(0, 2), (2, 3), (0, 3), (3, 5)}
