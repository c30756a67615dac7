"""A measured velocity at rest judged by its own covariance: a radar's poorly resolved vertical
axis reads tenths of a m/s at a stop, which must not veto the standstill a quiet IMU shows."""

from __future__ import annotations

from typing import Any

import numpy as np

from odometry.vio import VioParams, estimate_trajectory
from odometry.vio.records import VelocityMeasurement
from odometry.vio.standstill import REST_SPEED, velocity_at_rest
from tests.labeler.synthetic import SyntheticDrive, car_motion, make_drive
from tests.odometry.vio.noise import UNBIASED as NOISE

RADAR_COV = np.diag([0.05**2, 0.05**2, 0.2**2])  # the Doppler's floors: 0.05 m/s, 0.2 vertical


def _measured(v: list[float], cov: np.ndarray = RADAR_COV) -> VelocityMeasurement:
    return VelocityMeasurement(0, np.array(v, float), cov)


def test_the_plain_rule_takes_a_radars_vertical_noise_at_rest_for_motion() -> None:
    at_stop = _measured([0.01, -0.01, 0.33])  # arterial-car s104 at a stop: 1.6 sigma vertical
    assert not velocity_at_rest(at_stop)  # sigmas 0: the old 0.1 m/s in every direction
    assert velocity_at_rest(at_stop, sigmas=3.0)
    assert not velocity_at_rest(_measured([0.0, 0.0, 0.7]), sigmas=3.0)  # beyond 3 sigma


def test_well_measured_axes_keep_the_speed_limit() -> None:
    assert not velocity_at_rest(_measured([0.12, 0.0, 0.0]), sigmas=3.0)  # a creep ahead
    assert not velocity_at_rest(_measured([0.08, 0.08, 0.0]), sigmas=3.0)  # the norm counts
    assert velocity_at_rest(_measured([0.05, 0.05, 0.0]), sigmas=3.0)
    tight = _measured([0.0, 0.0, 0.15], np.eye(3) * 0.01**2)  # every axis resolved
    assert not velocity_at_rest(tight, sigmas=3.0)
    assert REST_SPEED == 0.1


def test_the_poor_axis_is_the_covariances_not_the_frames() -> None:
    c, s = np.cos(0.3), np.sin(0.3)  # a radar pitched 0.3 rad in the body frame
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    cov = R @ RADAR_COV @ R.T
    along_poor = R @ np.array([0.0, 0.0, 0.3])
    assert velocity_at_rest(_measured(along_poor.tolist(), cov), sigmas=3.0)
    across = R @ np.array([0.15, 0.0, 0.0])
    assert not velocity_at_rest(_measured(across.tolist(), cov), sigmas=3.0)


def _noisy_radar(drive: SyntheticDrive, vertical_sigma: float) -> list[VelocityMeasurement]:
    """Body velocities at every other camera frame with the radar's noise: 0.02 m/s across,
    ``vertical_sigma`` along its vertical axis."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(0, len(drive.gt_t_ns), 2):
        v = drive.gt_poses[k, :3, :3].T @ drive.gt_v[k]
        v = v + rng.normal(0, [0.02, 0.02, vertical_sigma])
        out.append(VelocityMeasurement(int(drive.gt_t_ns[k]), v, RADAR_COV))
    return out


def test_a_quiet_stop_with_a_noisy_vertical_doppler_is_held_still() -> None:
    drive = make_drive(
        car_motion(3, static_s=4.0), seconds=6.0, camera_hz=20, gyro_bias=(0, 0, 0.004), **NOISE
    )
    velocities = _noisy_radar(drive, vertical_sigma=0.2)
    standing = [m for m in velocities if m.t_ns < drive.gt_t_ns[0] + 4e9]
    assert sum(np.linalg.norm(m.v_body) >= 0.1 for m in standing) > len(standing) // 2

    def solve(sigmas: float) -> Any:
        params = VioParams(covariances=False, rest_velocity_sigmas=sigmas)
        return estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, params, velocities)

    old, new = solve(0.0), solve(3.0)
    assert new.init_mode == "static"
    assert new.stats["still_keyframes"] >= 30  # held still through the 4 s standing
    assert old.stats["still_keyframes"] < 10  # the old rule: most stops vetoed
    for traj, drift_m, bias_err in ((new, 0.01, 1e-3), (old, 0.05, 2e-3)):
        still = traj.t_ns < drive.gt_t_ns[0] + 4e9
        drift = np.linalg.norm(traj.positions[still] - traj.positions[0], axis=1).max()
        error = abs(traj.gyro_bias[0, 2] - 0.004)  # rad/s, the yaw rate's bias
        if traj is new:
            assert drift < drift_m
            assert error < bias_err
        else:  # the failure this guards against: the stop drifts, the bias goes unmeasured
            assert drift > drift_m
            assert error > bias_err


def test_in_hindsight_a_smooth_start_is_no_rest_though_its_first_readings_are() -> None:
    from odometry.vio.smoother import _rest_ahead

    # urban-car 700's start: forward readings 0.016-0.094 m/s (under 0.1), then faster
    times = np.arange(10, dtype=np.int64) * 100_000_000
    forward = [0.0, 0.0, 0.0, 0.0, 0.016, 0.038, 0.049, 0.08, 0.13, 0.2]
    velocities = [
        VelocityMeasurement(int(t), np.array([v, 0.0, 0.2]), RADAR_COV)
        for t, v in zip(times, forward, strict=True)
    ]
    hindsight = VioParams(rest_velocity_sigmas=3.0)
    at = int(times[3])  # the window up to here is at rest; the next half-second is not
    assert not _rest_ahead(velocities, times, at, hindsight)
    assert _rest_ahead(
        velocities, times, int(times[0]) - 1, hindsight.model_copy(update={"static_window_s": 0.35})
    )  # the readings ahead all at rest
    assert _rest_ahead(velocities, times, at, hindsight.model_copy(update={"causal_output": True}))
    assert _rest_ahead(velocities, times, at, VioParams())  # the old rule: no look-ahead
