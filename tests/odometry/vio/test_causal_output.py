"""``VioParams.causal_output``: each keyframe as the fixed-lag smoother had it at its own time,
and with ``causal_lag_s`` also as the window re-solved it up to that lag later."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from odometry.vio import VioParams, VioTrajectory, estimate_trajectory
from shared.logs import ImuSeries
from shared.metrics import ate
from tests.labeler.synthetic import car_motion, make_drive
from tests.odometry.vio.noise import NOISE

CAUSAL = VioParams(
    causal_output=True,
    update_every=1,
    final_batch_iterations=0,
    retriangulation_passes=0,
    covariances=False,
)
LAGGED = CAUSAL.model_copy(update={"causal_lag_s": 0.5})


def _cut(imu: ImuSeries, end_ns: int) -> ImuSeries:
    keep = imu.t_ns <= end_ns
    return ImuSeries(imu.t_ns[keep], imu.accel[keep], imu.gyro[keep])


@pytest.fixture(scope="module")
def drive() -> Any:
    """A 6 s car drive from a 2 s standstill."""
    return make_drive(car_motion(1, static_s=2.0), seconds=6.0, camera_hz=20, **NOISE)


@pytest.fixture(scope="module")
def lagged_runs(drive: Any) -> tuple[VioTrajectory, VioTrajectory]:
    """The causal VIO with a 0.5 s lag on the whole drive and on its first 4.5 s."""
    full = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, LAGGED)
    cut_ns = int(drive.gt_t_ns[0] + 4.5e9)
    frames = [f for f in drive.frames if f.t_ns <= cut_ns]
    part = estimate_trajectory(_cut(drive.imu, cut_ns), frames, drive.T_body_camera, LAGGED)
    return full, part


def test_causal_poses_do_not_change_when_the_future_is_cut_off(
    lagged_runs: tuple[VioTrajectory, VioTrajectory],
) -> None:
    full, part = lagged_runs
    n = len(part.t_ns)
    assert n > 20
    assert np.array_equal(part.t_ns, full.t_ns[:n])
    # data after 4.5 s changed nothing before it: every pose came from the past alone
    assert np.allclose(part.T_world_body, full.T_world_body[:n], atol=1e-9)
    assert np.allclose(part.velocity, full.velocity[:n], atol=1e-9)
    assert np.isnan(full.covariance).all()  # no marginals in the causal setting


def test_a_lagged_state_does_not_change_when_data_after_its_lag_is_cut_off(
    lagged_runs: tuple[VioTrajectory, VioTrajectory],
) -> None:
    full, part = lagged_runs
    assert full.lagged is not None
    assert part.lagged is not None
    n = len(part.t_ns)
    # a keyframe whose re-solve came before the cut was taken from the same solve in both runs
    done = full.lagged.solved_ns[:n] <= part.t_ns[-1]
    assert done.sum() > 20
    assert np.array_equal(part.lagged.solved_ns[done], full.lagged.solved_ns[:n][done])
    same = np.allclose(
        part.lagged.T_world_body[done], full.lagged.T_world_body[:n][done], atol=1e-9
    )
    assert same
    assert np.allclose(part.lagged.velocity[done], full.lagged.velocity[:n][done], atol=1e-9)
    # the newest ones were re-solved less far in the cut run
    assert (part.lagged.solved_ns[~done] < full.lagged.solved_ns[:n][~done]).all()


def test_a_lag_records_later_solves_and_leaves_the_published_states_as_they_were(
    drive: Any, lagged_runs: tuple[VioTrajectory, VioTrajectory]
) -> None:
    plain = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, CAUSAL)
    lag = lagged_runs[0]
    assert plain.lagged is None
    assert lag.lagged is not None
    # a causal run reports its window's outliers, runaway restarts and steadied steps
    assert {"window_outliers", "diverged_steps", "window_steadied"} <= set(plain.stats)
    assert plain.stats["window_steadied"] == 0.0  # a clean drive has no indeterminate step
    # the published (lag 0) states are the same bytes: the recorder only reads the window
    assert np.array_equal(lag.T_world_body, plain.T_world_body)
    assert np.array_equal(lag.velocity, plain.velocity)
    assert np.array_equal(lag.accel_bias, plain.accel_bias)
    delay = lag.lagged.solved_ns - lag.t_ns
    assert (delay >= 0).all()
    assert (delay <= 0.5e9 + 1e6).all()
    # keyframes 0.5 s before the log's end were re-solved 0.5 s later (5 keyframes at 10 Hz)
    inner = lag.t_ns <= lag.t_ns[-1] - 0.5e9
    assert np.all(np.abs(delay[inner] - 0.5e9) < 1e6)
    assert delay[-1] == 0  # the last keyframe has no later solve
    assert np.array_equal(lag.lagged.T_world_body[-1], lag.T_world_body[-1])
    moved = np.linalg.norm(lag.lagged.velocity[inner] - lag.velocity[inner], axis=1)
    assert moved.max() > 1e-4  # later measurements moved the re-solved velocities
    truth = drive.gt_poses[np.searchsorted(drive.gt_t_ns, lag.t_ns)][:, :3, 3]
    assert ate(lag.lagged.positions, truth) < 0.1


def test_hindsight_poses_do_change_with_the_future_and_causal_ones_still_track(
    drive: Any, lagged_runs: tuple[VioTrajectory, VioTrajectory]
) -> None:
    params = VioParams(covariances=False, causal_lag_s=0.5)  # a lag is of the causal output only
    hindsight = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, params)
    causal = lagged_runs[0]
    assert hindsight.lagged is None
    assert np.array_equal(hindsight.t_ns, causal.t_ns)
    truth = drive.gt_poses[np.searchsorted(drive.gt_t_ns, causal.t_ns)][:, :3, 3]
    assert not np.allclose(hindsight.positions, causal.positions, atol=1e-6)
    assert ate(causal.positions, truth) < 0.1
