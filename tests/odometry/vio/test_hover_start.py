"""The hover start: a drone that drifts too slowly for vision to give a path, turning as it
holds its place, starts level at once; a moving drone or a biased gyro gets none (synthetic
drives with a known answer)."""

from __future__ import annotations

import numpy as np

from odometry.vio import ImuStream, VioParams, estimate_trajectory
from odometry.vio.imu import preintegration_params
from odometry.vio.initialization import hover_state
from odometry.vio.smoother import select_keyframes
from shared.metrics import ate
from tests.labeler.synthetic import Motion, SyntheticDrive, drone_motion, make_drive
from tests.odometry.vio.noise import UNBIASED as NOISE

FAST = VioParams(covariances=False)
PIM = preintegration_params(FAST.imu)


def _hover(seed: int = 1) -> Motion:
    """A drone holding its place: a few centimetres of drift (about 0.05 m/s), while it turns
    and tilts by a few degrees, as a hovering multicopter does."""
    rng = np.random.default_rng(seed)
    amp = np.array([[0.1], [0.08], [0.05], [0.1], [0.04], [0.04]])
    freq = np.array([[0.5], [0.6], [0.7], [0.8], [1.5], [1.3]])
    return Motion(amp, freq, rng.uniform(0, 2 * np.pi, (6, 1)))


def _keyframes(drive: SyntheticDrive) -> list:
    return [drive.frames[i] for i in select_keyframes(drive.frames, FAST.keyframe_interval_s)]


def _tilt_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    up = (R_est @ [0.0, 0.0, 1.0]) @ (R_true @ [0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(up, -1.0, 1.0))))


def test_a_hovering_drone_that_turns_starts_level_at_rest() -> None:
    drive = make_drive(_hover(), seconds=3.0, camera_hz=20, max_features=30, **NOISE)
    state = hover_state(ImuStream(drive.imu), PIM, _keyframes(drive), 0, drive.T_body_camera, FAST)
    assert state is not None
    assert state.mode == "hover"
    assert np.allclose(state.velocity, 0.0)
    # the start is level to the truth (its yaw is its own): gravity from the mean force
    assert _tilt_deg(state.T_world_body[0, :3, :3], drive.gt_poses[0, :3, :3]) < 1.0


def test_a_moving_drone_is_no_hover() -> None:
    drive = make_drive(drone_motion(2), seconds=3.0, camera_hz=20, max_features=30, **NOISE)
    keyframes = _keyframes(drive)
    assert hover_state(ImuStream(drive.imu), PIM, keyframes, 0, drive.T_body_camera, FAST) is None


def test_a_biased_gyro_turns_where_the_features_do_not_so_it_is_no_hover() -> None:
    drive = make_drive(
        _hover(), seconds=3.0, camera_hz=20, max_features=30, gyro_bias=(0.0, 0.02, 0.08), **NOISE
    )
    keyframes = _keyframes(drive)
    assert hover_state(ImuStream(drive.imu), PIM, keyframes, 0, drive.T_body_camera, FAST) is None


def test_a_hovering_drone_starts_at_its_first_keyframe_and_holds_its_place() -> None:
    # vision alone gives no path here (a few centimetres of drift), so without the hover start
    # the log would wait for motion
    drive = make_drive(_hover(), seconds=5.0, camera_hz=20, max_features=30, **NOISE)
    traj = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, FAST)
    assert traj.init_mode == "hover"
    assert traj.stats["init_delay_s"] == 0.0
    truth = drive.gt_poses[np.searchsorted(drive.gt_t_ns, traj.t_ns), :3, 3]
    assert ate(traj.positions, truth) < 0.1  # 0.056 m over 5 s of hovering, little parallax
