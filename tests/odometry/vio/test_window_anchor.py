"""``VioParams.window_anchor_interval_s``: the causal window's newest velocity held, every so
often, to a batch solve of every factor so far; causal, and only in the causal setting."""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import V

from odometry.pipeline.causal import CAUSAL_ANCHOR_INTERVAL_S, causal_settings
from odometry.settings import OdometrySettings
from odometry.vio import VioParams, VioTrajectory, estimate_trajectory
from odometry.vio.anchor import ANCHOR_AFTER_S, past_solve, velocity_prior
from shared.logs import ImuSeries
from shared.metrics import ate
from tests.labeler.synthetic import car_motion, make_drive
from tests.odometry.vio.noise import NOISE
from tests.odometry.vio.test_causal_output import CAUSAL

ANCHORED = CAUSAL.model_copy(update={"window_anchor_interval_s": 1.0})


@pytest.fixture(scope="module")
def drive() -> Any:
    """An 8 s car drive from a 2 s standstill."""
    return make_drive(car_motion(1, static_s=2.0), seconds=8.0, camera_hz=20, **NOISE)


@pytest.fixture(scope="module")
def runs(drive: Any) -> tuple[VioTrajectory, VioTrajectory, VioTrajectory]:
    """The causal VIO without anchors, with them, and with them on the first 6.5 s only."""
    plain = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, CAUSAL)
    anchored = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, ANCHORED)
    cut_ns = int(drive.gt_t_ns[0] + 6.5e9)
    keep = drive.imu.t_ns <= cut_ns
    imu = ImuSeries(drive.imu.t_ns[keep], drive.imu.accel[keep], drive.imu.gyro[keep])
    frames = [f for f in drive.frames if f.t_ns <= cut_ns]
    part = estimate_trajectory(imu, frames, drive.T_body_camera, ANCHORED)
    return plain, anchored, part


def test_anchors_start_after_their_delay_and_leave_earlier_keyframes_as_they_were(
    drive: Any, runs: tuple[VioTrajectory, VioTrajectory, VioTrajectory]
) -> None:
    plain, anchored, _ = runs
    assert plain.stats["window_anchors"] == 0.0
    # from 5 s to the end of the 8 s drive (keyframes at 10 Hz): 5, 6, 7 and 8 s
    assert anchored.stats["window_anchors"] >= 3
    assert np.array_equal(plain.t_ns, anchored.t_ns)
    t_s = (anchored.t_ns - anchored.t_ns[0]) / 1e9
    # an anchor enters the window at the step after it: up to the first one nothing changed
    before = t_s <= ANCHOR_AFTER_S + 0.05
    assert np.array_equal(plain.T_world_body[before], anchored.T_world_body[before])
    assert np.array_equal(plain.velocity[before], anchored.velocity[before])
    moved = np.linalg.norm(plain.velocity[~before] - anchored.velocity[~before], axis=1)
    assert moved.max() > 1e-6
    truth = drive.gt_poses[np.searchsorted(drive.gt_t_ns, anchored.t_ns)][:, :3, 3]
    assert ate(anchored.positions, truth) < 0.1


def test_an_anchored_window_is_still_causal(
    runs: tuple[VioTrajectory, VioTrajectory, VioTrajectory],
) -> None:
    _, full, part = runs
    n = len(part.t_ns)
    assert part.stats["window_anchors"] >= 1
    assert np.array_equal(part.t_ns, full.t_ns[:n])
    # the anchors solve the past only: data after 6.5 s changed nothing before it
    assert np.allclose(part.T_world_body, full.T_world_body[:n], atol=1e-9)
    assert np.allclose(part.velocity, full.velocity[:n], atol=1e-9)


def test_the_hindsight_solve_takes_no_anchor(drive: Any) -> None:
    hindsight = VioParams(covariances=False, retriangulation_passes=0)
    plain = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, hindsight)
    asked = hindsight.model_copy(update={"window_anchor_interval_s": 1.0})
    same = estimate_trajectory(drive.imu, drive.frames, drive.T_body_camera, asked)
    assert np.array_equal(plain.T_world_body, same.T_world_body)
    assert np.array_equal(plain.velocity, same.velocity)
    assert "window_anchors" not in same.stats


def test_causal_settings_anchor_the_window_only_in_a_mode_that_has_an_interval() -> None:
    base = OdometrySettings()
    assert base.vio.window_anchor_interval_s == 0.0  # the labeler's VIO: never
    for use_doppler in (False, True):
        vio = causal_settings(base, use_doppler=use_doppler).vio
        assert vio.window_anchor_interval_s == CAUSAL_ANCHOR_INTERVAL_S.get(use_doppler, 0.0)
    assert causal_settings(base, use_doppler=True).vio.window_anchor_interval_s == 0.0


def test_the_anchor_factor_holds_the_velocity_the_past_solve_gave() -> None:
    graph = gtsam.NonlinearFactorGraph()
    graph.add(velocity_prior(V(3), np.array([8.0, 0.5, 0.0]), 0.05))
    start = gtsam.Values()
    start.insert(V(3), np.zeros(3))
    solved = past_solve(graph, start, 5)
    assert solved is not None
    assert np.allclose(solved.atVector(V(3)), [8.0, 0.5, 0.0])
    assert graph.error(solved) < 1e-12
