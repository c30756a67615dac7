"""Starting the VIO on real platforms: a vibrating standstill with a gyro bias and sparse
tracks, a VINS-style moving start with 15 tracks, a start found late in the log, and a log
that cannot start at all (synthetic drives with a known answer)."""

from __future__ import annotations

import numpy as np
import pytest

from odometry.vio import (
    FeatureFrame,
    ImuStream,
    InitializationError,
    VioParams,
    estimate_trajectory,
)
from odometry.vio.gyro_bias import gyro_bias_from_rotations
from odometry.vio.imu import preintegration_params
from odometry.vio.initialization import (
    InitialState,
    moving_state,
    velocity_disagreement,
    window_rotations,
)
from odometry.vio.records import VelocityMeasurement
from odometry.vio.sfm import window_structure
from odometry.vio.smoother import select_keyframes
from odometry.vio.standstill import (
    camera_still,
    steady_imu,
    velocities_at_rest,
    vibrating_standstill,
)
from shared.geometry import rotation_angle
from shared.logs import ImuSeries
from shared.metrics import ate
from tests.labeler.synthetic import Motion, SyntheticDrive, car_motion, drone_motion, make_drive
from tests.odometry.vio.noise import UNBIASED as NOISE

FAST = VioParams(covariances=False)
BIAS = (0.0, 0.02, 0.08)  # rad/s, the real log's (MicroEuroc: 0.08 about one axis)


def _vibrating(
    drive: SyntheticDrive,
    accel_std: float,
    gyro_std: float,
    lines: tuple[tuple[float, float], ...] = ((37.0, 0.7), (61.0, 0.5)),
) -> ImuSeries:
    """The drive's IMU with vibration ``lines`` ((Hz, share of the std), by default rotor lines
    at 37 and 61 Hz; lines above the IMU's Nyquist rate alias) and broadband vibration on top."""
    rng = np.random.default_rng(5)
    t = (drive.imu.t_ns - drive.imu.t_ns[0]) / 1e9
    acc, gyr = drive.imu.accel.copy(), drive.imu.gyro.copy()
    for hz, share in lines:
        phase = rng.uniform(0, 2 * np.pi, (2, 3))
        acc += share * accel_std * np.sqrt(2) * np.sin(2 * np.pi * hz * t[:, None] + phase[0])
        gyr += share * gyro_std * np.sqrt(2) * np.sin(2 * np.pi * hz * t[:, None] + phase[1])
    acc += rng.normal(0, 0.5 * accel_std, acc.shape)
    gyr += rng.normal(0, 0.5 * gyro_std, gyr.shape)
    return ImuSeries(drive.imu.t_ns, acc, gyr)


def _radar_velocities(
    drive: SyntheticDrive, imu: ImuSeries, lever_arm: np.ndarray
) -> list[VelocityMeasurement]:
    """Body velocities at every other camera frame as a radar ``lever_arm`` from the body origin
    gives them: its own velocity less ``ω × r`` with the measured (biased, vibrating) rate."""
    rng = np.random.default_rng(7)
    out = []
    for k in range(0, len(drive.gt_t_ns), 2):
        t = int(drive.gt_t_ns[k])
        omega = imu.gyro[int(np.argmin(np.abs(imu.t_ns - t)))]
        v_body = drive.gt_poses[k, :3, :3].T @ drive.gt_v[k]
        true_rate = drive.motion.state(np.array([(t - drive.imu.t_ns[0]) / 1e9]))["omega"][0]
        v = v_body + np.cross(true_rate - omega, lever_arm) + rng.normal(0, 0.02, 3)
        out.append(VelocityMeasurement(t, v, np.diag([0.05**2, 0.05**2, 0.2**2])))
    return out


def _churned(frames: list[FeatureFrame], half_life_s: float, hz: float) -> list[FeatureFrame]:
    """The same observations with tracks broken at random, half of them living
    ``half_life_s`` (a real tracker loses and re-detects corners)."""
    rng = np.random.default_rng(6)
    p = 1 - 0.5 ** (1 / (half_life_s * hz))
    label: dict[int, int] = {}
    out = []
    for f in frames:
        ids = []
        for i in f.track_ids.tolist():
            if i not in label or rng.random() < p:
                label[i] = 10_000_000 + len(label) + int(rng.integers(1 << 30))
            ids.append(label[i])
        out.append(FeatureFrame(f.t_ns, np.array(ids, np.int64), f.xy))
    return out


def _truth_positions(drive: SyntheticDrive, t_ns: np.ndarray) -> np.ndarray:
    return drive.gt_poses[np.searchsorted(drive.gt_t_ns, t_ns), :3, 3]


@pytest.fixture(scope="module")
def standing() -> tuple[SyntheticDrive, ImuSeries, list[FeatureFrame]]:
    """6 s standing with a vibrating, biased IMU and 24 short-lived tracks, then driving."""
    drive = make_drive(
        car_motion(3, static_s=6.0),
        seconds=9.0,
        camera_hz=20,
        max_features=24,
        gyro_bias=BIAS,
        **NOISE,
    )
    imu = _vibrating(drive, accel_std=0.6, gyro_std=0.03)
    return drive, imu, _churned(drive.frames, 0.5, 20)


def test_a_vibrating_biased_standstill_fails_the_quiet_imu_test_but_the_camera_sees_it(
    standing: tuple[SyntheticDrive, ImuSeries, list[FeatureFrame]],
) -> None:
    drive, imu, frames = standing
    stream = ImuStream(imu)
    t0 = int(drive.gt_t_ns[0])
    t1 = t0 + 1_000_000_000
    params = VioParams()
    quiet = stream.is_still(t0, t1, params.static_gyro_std, params.static_accel_std)
    assert not quiet  # the old start read vibration as motion and the bias as a turn
    window = [f for f in frames if f.t_ns <= t1]
    kept = [
        len(np.intersect1d(a.track_ids, b.track_ids))
        for a, b in zip(window, window[10:], strict=False)
    ]
    assert 10 <= np.median(kept) <= 16  # sparse: about half of 24 survive 0.5 s
    assert camera_still(window, params)
    assert steady_imu(stream, t0, t1, params)
    moving = [f for f in frames if t0 + 7e9 <= f.t_ns <= t0 + 8e9]
    assert not camera_still(moving, params)


def test_vibrating_standstill_starts_static_and_reads_the_mean_rate_as_the_gyro_bias(
    standing: tuple[SyntheticDrive, ImuSeries, list[FeatureFrame]],
) -> None:
    drive, imu, frames = standing
    traj = estimate_trajectory(imu, frames, drive.T_body_camera, FAST)
    assert traj.init_mode == "static"
    assert traj.stats["init_delay_s"] == 0.0
    assert np.abs(traj.gyro_bias[0] - BIAS).max() < 3e-3
    still = traj.t_ns < drive.gt_t_ns[0] + 6e9
    drift = np.linalg.norm(traj.positions[still] - traj.positions[0], axis=1).max()
    assert drift < 0.02  # metres while standing
    assert ate(traj.positions, _truth_positions(drive, traj.t_ns)) < 0.15


def test_moving_start_with_15_tracks_and_a_gyro_bias_starts_within_two_seconds() -> None:
    drive = make_drive(
        drone_motion(2), seconds=8.0, camera_hz=20, max_features=15, gyro_bias=BIAS, **NOISE
    )
    assert max(len(f) for f in drive.frames) == 15
    traj = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, FAST)
    assert traj.init_mode == "moving"
    assert traj.stats["init_delay_s"] <= 2.0
    assert np.abs(traj.gyro_bias[0] - BIAS).max() < 3e-3
    assert ate(traj.positions, _truth_positions(drive, traj.t_ns)) < 0.05


def test_rotor_lines_folded_to_a_few_hertz_leave_the_moving_start_right() -> None:
    # a 100 Hz IMU under rotors at 96 and 192 Hz: the lines fold to 4 and 8 Hz, a rotation
    # error of milliradians per keyframe interval that no constant bias absorbs
    drive = make_drive(
        drone_motion(3), seconds=8.0, imu_hz=100.0, camera_hz=20, max_features=60, **NOISE
    )
    imu = _vibrating(drive, accel_std=0.7, gyro_std=0.06, lines=((96.0, 1.0), (192.0, 0.6)))
    traj = estimate_trajectory(imu, drive.frames, drive.T_body_camera, FAST)
    assert traj.init_mode == "moving"
    assert traj.stats["init_delay_s"] <= 2.0
    assert ate(traj.positions, _truth_positions(drive, traj.t_ns)) < 0.15  # was 1.65 m


def test_a_window_under_rotor_lines_starts_from_its_structure_at_the_true_speed() -> None:
    # the same rotor lines: the window's own structure (PnP path and rotations) gives the path,
    # and two starting scales of the refinement agree on the truth's speed
    drive = make_drive(
        drone_motion(3), seconds=4.0, imu_hz=100.0, camera_hz=20, max_features=60, **NOISE
    )
    imu = _vibrating(drive, accel_std=0.7, gyro_std=0.06, lines=((96.0, 1.0), (192.0, 0.6)))
    kf = select_keyframes(drive.frames, FAST.keyframe_interval_s)
    keyframes = [drive.frames[i] for i in kf]
    window = [k for k, i in enumerate(kf) if drive.frames[i].t_ns <= drive.frames[0].t_ns + 3e9]
    stream = ImuStream(imu)
    found = window_rotations(stream, keyframes, window, drive.T_body_camera, FAST)
    assert found is not None
    pim = preintegration_params(FAST.imu)
    args = (stream, pim, keyframes, window, drive.T_body_camera, FAST)
    assert moving_state(*args) is None  # the bearings with the gyro's rotations refuse
    state = moving_state(*args, (), None, found)
    assert state is not None
    assert state.mode == "moving"
    truth = np.linalg.norm(drive.gt_v[[kf[k] for k in window]], axis=1).mean()
    speed = np.linalg.norm(state.velocity, axis=1).mean()
    assert abs(speed / truth - 1.0) < 0.15  # a wrong scale is off by a factor (7.5 % here)


def test_a_window_without_acceleration_is_refused_not_started_at_a_wrong_scale() -> None:
    # straight and level at a constant 1.5 m/s: the IMU cannot tell the scale
    still_motion = Motion(np.zeros((6, 1)), np.ones((6, 1)), np.zeros((6, 1)), speed=1.5)
    drive = make_drive(still_motion, seconds=4.0, camera_hz=10, **NOISE)
    keyframes = [drive.frames[i] for i in select_keyframes(drive.frames, FAST.keyframe_interval_s)]
    pim = preintegration_params(FAST.imu)
    window = list(range(31))
    stream = ImuStream(drive.imu)
    state = moving_state(stream, pim, keyframes, window, drive.T_body_camera, FAST)
    assert state is None  # before: a start at 5 m/s


def _start_of(window: tuple[int, ...], yaw: float, body_v: np.ndarray) -> InitialState:
    """A moving start over keyframes ``window`` whose bodies face ``yaw`` and move at
    ``body_v`` (W, 3) in their own axes."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.tile(np.eye(4), (len(window), 1, 1))
    T[:, :3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = np.einsum("kij,kj->ki", T[:, :3, :3], body_v)
    return InitialState("moving", window[0], T, v, np.zeros(3), window)


def test_two_starts_agree_in_body_axes_whatever_their_yaw_and_a_wrong_scale_shows() -> None:
    body_v = np.column_stack([np.linspace(0.5, 1.5, 12), np.full(12, 0.2), np.zeros(12)])
    first = _start_of(tuple(range(12)), 0.0, body_v)
    # the window from the middle: keyframes 6..17, its own yaw (each start has yaw 0 at its
    # first keyframe), the same body velocities where the two overlap
    later_v = np.vstack([body_v[6:], body_v[-1:].repeat(6, axis=0)])
    later = _start_of(tuple(range(6, 18)), 1.3, later_v)
    assert velocity_disagreement(first, later) == pytest.approx(0.0, abs=1e-12)
    too_fast = _start_of(tuple(range(6, 18)), 1.3, 1.3 * later_v)
    disagreement = velocity_disagreement(first, too_fast)
    assert disagreement is not None
    assert disagreement == pytest.approx(0.3)  # 30 % of the speed there
    apart = _start_of(tuple(range(10, 22)), 0.0, body_v)
    assert velocity_disagreement(first, apart) is None  # two keyframes in common are too few


def test_structure_rotations_give_the_gyro_bias() -> None:
    drive = make_drive(drone_motion(2), seconds=3.0, camera_hz=10, gyro_bias=BIAS, **NOISE)
    frames = drive.frames
    structure = window_structure(frames, FAST.moving_init_min_parallax)
    assert structure is not None
    R_bc = drive.T_body_camera[:3, :3]
    R_truth = np.einsum(
        "ij,njk,kl->nil", R_bc.T @ drive.gt_poses[0, :3, :3].T, drive.gt_poses[:, :3, :3], R_bc
    )
    err = rotation_angle(np.einsum("nji,njk->nik", structure.R_c0_ck, R_truth))
    assert np.degrees(err.max()) < 1.0
    bias, rms = gyro_bias_from_rotations(ImuStream(drive.imu), frames, structure.R_c0_ck, R_bc)
    assert np.abs(bias - BIAS).max() < 5e-3  # from vision alone; the smoother refines it
    assert rms < 0.01


def test_start_is_searched_for_beyond_the_first_20_seconds() -> None:
    drive = make_drive(drone_motion(4), seconds=27.0, camera_hz=10, max_features=40, **NOISE)
    late = int(drive.gt_t_ns[0] + 22e9)
    frames = [f if f.t_ns >= late else FeatureFrame.empty(f.t_ns) for f in drive.frames]
    traj = estimate_trajectory(drive.imu, frames, drive.T_body_camera, FAST)
    assert traj.init_mode == "moving"
    assert 22.0 <= traj.stats["init_delay_s"] <= 24.0
    assert ate(traj.positions, _truth_positions(drive, traj.t_ns)) < 0.05


def test_a_log_that_cannot_start_keeps_a_clear_error() -> None:
    drive = make_drive(car_motion(1), seconds=8.0, camera_hz=10, **NOISE)
    blind = [FeatureFrame.empty(f.t_ns) for f in drive.frames]
    with pytest.raises(InitializationError, match="could not initialise: no standstill"):
        estimate_trajectory(drive.imu, blind, drive.T_body_camera, FAST, source="drive.mcap")
    kf = select_keyframes(blind, FAST.keyframe_interval_s)
    assert len(kf) > 40  # there were keyframes to search, every half second of them


def test_standstill_factors_hold_a_vibrating_standstill_that_vision_alone_cannot(
    standing: tuple[SyntheticDrive, ImuSeries, list[FeatureFrame]],
) -> None:
    # a camera that does not move gives tracks with no parallax: their smart factors are
    # degenerate, so at a standstill only the standstill factors stop the IMU's drift
    drive, imu, frames = standing
    still = [f for f in frames if f.t_ns < drive.gt_t_ns[0] + 5e9]
    held = estimate_trajectory(imu, still, drive.T_body_camera, FAST)
    free = VioParams(covariances=False, standstill_factors=False)
    alone = estimate_trajectory(imu, still, drive.T_body_camera, free)
    assert held.stats["still_keyframes"] > 40
    assert alone.stats["still_keyframes"] == 0
    assert np.linalg.norm(held.positions - held.positions[0], axis=1).max() < 0.02
    assert np.linalg.norm(alone.positions - alone.positions[0], axis=1).max() > 0.05


def test_a_radar_ahead_reads_a_yaw_bias_as_sideways_velocity_and_that_is_still_rest() -> None:
    bias = np.array([0.0, 0.0, 0.08])
    at_rest = -np.cross(bias, [2.0, 0.0, 0.0])  # 0.16 m/s sideways from a radar 2 m ahead
    assert velocities_at_rest([at_rest], bias, max_lever_arm=3.0)
    assert not velocities_at_rest([at_rest], bias, max_lever_arm=0.0)  # the old rule
    assert not velocities_at_rest([np.array([0.0, 0.0, 0.16])], bias, 3.0)  # along the bias
    assert not velocities_at_rest([np.array([0.5, 0.0, 0.0])], bias, 3.0)  # beyond |b| r
    assert velocities_at_rest([np.array([0.05, 0.0, 0.0])], np.zeros(3), 0.0)


def test_aliased_engine_lines_a_gyro_bias_and_a_radar_ahead_start_static() -> None:
    # a car idling: engine lines above the IMU's Nyquist rate (130 and 170 Hz at 200 Hz alias
    # to 70 and 30 Hz), a 0.08 rad/s gyro bias, and Doppler velocities from a radar 2 m ahead,
    # which read the bias through the lever arm as 0.16 m/s sideways while the car stands
    drive = make_drive(
        car_motion(3, static_s=4.0), seconds=6.0, camera_hz=20, gyro_bias=BIAS, **NOISE
    )
    imu = _vibrating(drive, accel_std=0.3, gyro_std=0.015, lines=((130.0, 0.7), (170.0, 0.5)))
    velocities = _radar_velocities(drive, imu, np.array([2.0, 0.0, 0.0]))
    standing = [m for m in velocities if m.t_ns < drive.gt_t_ns[0] + 3e9]
    assert min(np.linalg.norm(m.v_body) for m in standing) > 0.1  # the old rule: moving
    traj = estimate_trajectory(imu, drive.frames, drive.T_body_camera, FAST, velocities)
    assert traj.init_mode == "static"
    assert traj.stats["init_delay_s"] == 0.0
    assert np.abs(traj.gyro_bias[0] - BIAS).max() < 3e-3
    assert traj.stats["still_keyframes"] >= 35  # held still through the 4 s standing
    still = traj.t_ns < drive.gt_t_ns[0] + 4e9
    drift = np.linalg.norm(traj.positions[still] - traj.positions[0], axis=1).max()
    assert drift < 0.01  # metres while standing
    assert ate(traj.positions, _truth_positions(drive, traj.t_ns)) < 0.02


def test_a_quiet_imu_at_rest_is_never_a_vibrating_standstill() -> None:
    # a plain, quiet IMU whose Doppler reads a little above 0.1 m/s at rest (held-out
    # urban-car 501): the lever-arm rule is for a gyro with a bias, and a start marked
    # vibrating would let a steady IMU count as rest at the smooth start that follows
    quiet_bias = (0.0, 0.0, 0.01)  # rad/s, below the quiet test's 0.02
    drive = make_drive(
        car_motion(3, static_s=4.0), seconds=6.0, camera_hz=20, gyro_bias=quiet_bias, **NOISE
    )
    stream = ImuStream(drive.imu)
    params = VioParams()
    window = [f for f in drive.frames if f.t_ns <= drive.gt_t_ns[0] + 1e9]
    t0, t1 = window[0].t_ns, window[-1].t_ns
    assert stream.is_still(t0, t1, params.static_gyro_std, params.static_accel_std)
    assert camera_still(window, params)
    at_rest = [VelocityMeasurement(f.t_ns, np.array([0.0, 0.105, 0.0]), np.eye(3)) for f in window]
    _, gyro = stream.window(t0, t1)
    assert velocities_at_rest([m.v_body for m in at_rest], gyro.mean(axis=0), 3.0)
    assert vibrating_standstill(stream, window, params, at_rest) is None
    shaken = ImuStream(_vibrating(drive, accel_std=0.6, gyro_std=0.03))
    assert vibrating_standstill(shaken, window, params) is not None
