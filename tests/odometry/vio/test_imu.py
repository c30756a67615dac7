"""IMU preintegration and stationarity against exact synthetic motion."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from odometry.vio import ImuNoise, ImuStream, VioInputError, dead_reckon, preintegration_params
from odometry.vio.imu import gravity_aligned_rotation
from shared.geometry import rotation_angle
from shared.logs import ImuSeries
from tests.labeler.synthetic import Motion, car_motion, drone_motion, make_drive


@pytest.mark.parametrize("motion", [car_motion(1), drone_motion(2)], ids=["car", "drone"])
def test_preintegration_of_exact_imu_reproduces_the_motion(motion: Motion) -> None:
    drive = make_drive(motion, seconds=5.0, imu_hz=200, camera_hz=10)
    stream = ImuStream(drive.imu)
    poses = dead_reckon(
        stream,
        preintegration_params(ImuNoise()),
        drive.gt_t_ns,
        drive.gt_poses[0],
        drive.gt_v[0],
        gtsam.imuBias.ConstantBias(),
    )
    pos_err = np.linalg.norm(poses[:, :3, 3] - drive.gt_poses[:, :3, 3], axis=1)
    rot_err = rotation_angle(np.einsum("nji,njk->nik", poses[:, :3, :3], drive.gt_poses[:, :3, :3]))
    assert pos_err.max() < 0.01  # metres, after tens of metres of motion
    assert np.degrees(rot_err.max()) < 0.05


def test_one_preintegrated_interval_matches_the_exact_relative_motion() -> None:
    drive = make_drive(drone_motion(4), seconds=2.0, imu_hz=400, camera_hz=10)
    stream = ImuStream(drive.imu)
    a, b = 3, 9
    pim = stream.preintegrate(
        preintegration_params(ImuNoise()),
        int(drive.gt_t_ns[a]),
        int(drive.gt_t_ns[b]),
        gtsam.imuBias.ConstantBias(),
    )
    start = gtsam.NavState(gtsam.Pose3(drive.gt_poses[a]), drive.gt_v[a])
    pred = pim.predict(start, gtsam.imuBias.ConstantBias())
    assert np.allclose(pred.pose().translation(), drive.gt_poses[b, :3, 3], atol=2e-3)
    assert np.allclose(pred.velocity(), drive.gt_v[b], atol=5e-3)
    assert pim.deltaTij() == pytest.approx((drive.gt_t_ns[b] - drive.gt_t_ns[a]) / 1e9)


def test_interval_outside_the_imu_span_is_an_input_error() -> None:
    drive = make_drive(car_motion(0), seconds=1.0)
    stream = ImuStream(drive.imu)
    with pytest.raises(VioInputError, match="outside the IMU"):
        stream.pieces(stream.start_ns - 1, stream.end_ns)


def test_pieces_interpolate_as_over_the_whole_series() -> None:
    """Integration steps built from the samples around an interval are, to the byte, those
    interpolated over the whole series: at sample times, between them, at the series' ends,
    an empty interval."""
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.integers(2_000_000, 8_000_000, 400)).astype(np.int64)
    stream = ImuStream(ImuSeries(t, rng.normal(0, 3, (400, 3)), rng.normal(0, 0.5, (400, 3))))
    base = (t - t[0]).astype(np.float64)
    inner = [(int(t[5]), int(t[40])), (int(t[5]) + 1, int(t[40]) - 1), (int(t[100]),) * 2]
    cases = [(int(t[0]), int(t[-1])), (int(t[0]), int(t[3]) + 7), *inner]
    starts, spans = rng.integers(t[0], t[300], 50), t[:50] - t[0]  # spans from 0 to ~0.25 s
    cases += [(int(a), int(a + b)) for a, b in zip(starts, spans, strict=True)]
    for t0, t1 in cases:
        lo = np.searchsorted(t, t0, side="right")
        hi = np.searchsorted(t, t1, side="left")
        cuts = np.concatenate([[t0], t[lo:hi], [t1]]).astype(np.int64)
        rel = (cuts - t[0]).astype(np.float64)
        acc = np.stack([np.interp(rel, base, stream.accel[:, i]) for i in range(3)], -1)
        gyr = np.stack([np.interp(rel, base, stream.gyro[:, i]) for i in range(3)], -1)
        keep = np.diff(cuts) > 0
        dt, a, g = stream.pieces(t0, t1)
        np.testing.assert_array_equal(dt, (np.diff(cuts) * 1e-9)[keep])
        np.testing.assert_array_equal(a, (0.5 * (acc[1:] + acc[:-1]))[keep])
        np.testing.assert_array_equal(g, (0.5 * (gyr[1:] + gyr[:-1]))[keep])


def test_stream_rejects_backwards_time_and_too_few_samples() -> None:
    with pytest.raises(VioInputError, match="at least 2"):
        ImuStream(ImuSeries.empty())
    t = np.array([0, 10, 5], np.int64)
    series = ImuSeries(t, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(VioInputError, match="backwards"):
        ImuStream(series, source="bad.mcap")


def test_gaps_are_found_between_samples() -> None:
    drive = make_drive(car_motion(0), seconds=2.0, imu_hz=100)
    keep = np.ones(len(drive.imu), bool)
    keep[50:70] = False  # a 0.2 s hole
    imu = drive.imu
    stream = ImuStream(ImuSeries(imu.t_ns[keep], imu.accel[keep], imu.gyro[keep]))
    gaps = stream.gaps()
    assert len(gaps) == 1
    assert gaps[0].end_ns - gaps[0].start_ns == pytest.approx(0.21e9, rel=0.01)


def test_standing_vehicle_is_still_and_a_moving_one_is_not() -> None:
    drive = make_drive(
        car_motion(3, static_s=2.0), seconds=5.0, accel_noise=1.7e-3, gyro_noise=2.4e-4
    )
    stream = ImuStream(drive.imu)
    t0 = stream.start_ns
    assert stream.is_still(t0, t0 + 1_500_000_000, 0.01, 0.06)
    assert not stream.is_still(t0 + 2_500_000_000, t0 + 4_000_000_000, 0.01, 0.06)


def test_gravity_alignment_levels_a_tilted_body() -> None:
    R_true = gtsam.Rot3.Ypr(0.7, 0.1, -0.2).matrix()
    f = R_true.T @ np.array([0.0, 0.0, 9.81])  # specific force at rest
    R = gravity_aligned_rotation(f)
    assert np.allclose(R @ f, [0.0, 0.0, 9.81], atol=1e-9)
    assert abs(np.arctan2(R[1, 0], R[0, 0])) < 1e-9  # yaw is the gauge: zero
