"""The causal window's outlier rejection (``VioParams.window_outlier_threshold``): a landmark on
a moving object leaves the window after a solve; the static scene stays; a causal VIO holds
past a crossing vehicle only with it. And the window's restart from the IMU's prediction after
a runaway solve (VINS-Fusion's failure reset), which the hindsight sweep never does."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, V, X

from odometry.vio import FeatureFrame, VioParams, estimate_trajectory
from odometry.vio.divergence import runaway
from odometry.vio.graph import VisualInertialGraph
from shared.geometry import se3_inv, transform_points
from shared.metrics import ate
from tests.labeler.synthetic import T_BODY_CAMERA, SyntheticDrive, car_motion, make_drive
from tests.odometry.vio.noise import NOISE
from tests.odometry.vio.test_causal_output import CAUSAL

LATERAL = 0.2  # m per keyframe: the mover also drifts sideways, which no static point does
STATIC = np.array(
    [[12.0, 4.0, 1.0], [15.0, -5.0, 2.0], [9.0, 3.0, -1.0], [20.0, 1.0, 0.5], [14.0, -2.0, -0.5]]
)


def _window(threshold: float, n: int = 8) -> tuple[VisualInertialGraph, list[int]]:
    """A graph whose keyframes are held by tight pose priors at the truth (driving 1 m per
    keyframe along x), seeing five static points and one that drives along with the camera at
    0.6 m per keyframe (a lead car), solved once per keyframe; the landmark ids of each
    track."""
    params = VioParams(window_outlier_threshold=threshold, min_track_length=3)
    graph = VisualInertialGraph(params, T_BODY_CAMERA)
    noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)
    for k in range(n):
        T = np.eye(4)
        T[0, 3] = float(k)
        mover = np.array([[10.0 + 0.6 * k, 1.5 + LATERAL * k, 0.3]])
        pc = transform_points(se3_inv(T @ T_BODY_CAMERA), np.vstack([STATIC, mover]))
        frame = FeatureFrame(k * 100_000_000, np.arange(6, dtype=np.int64), pc[:, :2] / pc[:, 2:])
        t_s = k * 0.1
        graph.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(T), noise))
        graph.insert(X(k), gtsam.Pose3(T), t_s)
        poses = {
            j: graph.values.atPose3(X(j)).matrix() for j in range(k) if graph.values.exists(X(j))
        }
        poses[k] = T
        graph.observe(k, t_s, frame, poses)
        graph.update()
    ids = [graph.tracks[t].landmark for t in range(6)]
    return graph, [-1 if j is None else j for j in ids]


def _projections_of(graph: VisualInertialGraph, landmark: int) -> int:
    factors = graph.smoother.getFactors()
    return sum(
        1
        for i in range(factors.size())
        if isinstance(f := factors.at(i), gtsam.GenericProjectionFactorCal3_S2)
        and f.keys()[1] == L(landmark)
    )


def test_a_landmark_on_a_moving_object_leaves_the_window_and_the_scene_stays() -> None:
    graph, ids = _window(threshold=0.006)
    assert min(ids) >= 0  # every track became a landmark
    mover = ids[5]
    assert graph.window_outliers == {mover}
    assert not graph.tracks[5].causal  # its later views stay out of the window
    assert _projections_of(graph, mover) == 0  # removed at the next step
    assert all(_projections_of(graph, j) >= 3 for j in ids[:5])
    # the whole-log graph keeps every view of it
    assert len(graph.landmark_factors[mover]) > 3


def test_without_a_threshold_the_moving_landmark_stays_in_the_window() -> None:
    graph, ids = _window(threshold=0.0)
    assert graph.window_outliers == set()
    assert _projections_of(graph, ids[5]) >= 3


def _runaway_window(causal: bool) -> tuple[VisualInertialGraph, gtsam.Values]:
    """Two keyframes; the second's velocity is queued at 5 m/s (the IMU's prediction) while a
    bad factor pulls the solve to 806 m/s."""
    graph = VisualInertialGraph(VioParams(causal_output=causal), T_BODY_CAMERA)
    tight6 = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    tight3 = gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)
    empty = np.zeros(0, np.int64), np.zeros((0, 2))
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.0]
    bias = gtsam.imuBias.ConstantBias(np.array([0.01, 0.0, 0.0]), np.zeros(3))
    for k, (pose, v) in enumerate([(np.eye(4), np.zeros(3)), (T, np.array([5.0, 0.0, 0.0]))]):
        target = np.array([806.0, 0.0, 0.0]) if k else v
        graph.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(pose), tight6))
        graph.add(gtsam.PriorFactorVector(V(k), target, tight3))
        graph.add(gtsam.PriorFactorConstantBias(B(k), bias, tight6))
        graph.insert(X(k), gtsam.Pose3(pose), 0.1 * k)
        graph.insert(V(k), v, 0.1 * k)
        graph.insert(B(k), bias, 0.1 * k)
        graph.observe(k, 0.1 * k, FeatureFrame(k * 100_000_000, *empty), {})
        estimate = graph.update()
    return graph, estimate


def test_a_runaway_causal_solve_restarts_the_window_from_the_queued_prediction() -> None:
    graph, estimate = _runaway_window(causal=True)
    assert graph.runaways == 1
    assert graph.restarts == 1
    assert np.allclose(estimate.atVector(V(1)), [5.0, 0.0, 0.0])
    assert np.allclose(estimate.atPose3(X(1)).translation(), [0.5, 0.0, 0.0])
    assert np.allclose(estimate.atConstantBias(B(1)).accelerometer(), [0.01, 0.0, 0.0])
    assert not estimate.exists(X(0))  # a fresh window from the newest keyframe


def test_the_hindsight_sweep_keeps_a_runaway_solve_for_its_whole_log_pass() -> None:
    graph, estimate = _runaway_window(causal=False)
    assert graph.runaways == 0
    assert np.allclose(estimate.atVector(V(1)), [806.0, 0.0, 0.0], atol=1e-3)


def test_runaway_states_are_too_fast_non_finite_or_beyond_an_imus_bias() -> None:
    ok = gtsam.imuBias.ConstantBias(np.array([0.05, 0.0, 0.0]), np.array([0.0, 0.0, 0.01]))
    assert not runaway(np.array([30.0, 0.0, 0.0]), ok)
    assert runaway(np.array([806.0, 0.0, 0.0]), ok)
    assert runaway(np.array([np.nan, 0.0, 0.0]), ok)
    assert runaway(np.zeros(3), gtsam.imuBias.ConstantBias(np.array([3.0, 0, 0]), np.zeros(3)))
    assert runaway(np.zeros(3), gtsam.imuBias.ConstantBias(np.zeros(3), np.array([0, 0, 1.5])))


def _with_crossing_vehicle(drive: SyntheticDrive) -> list[FeatureFrame]:
    """``drive``'s frames with 15 tracked points of a vehicle that, from 3 s on, crosses the
    road 14 m ahead of where the ego was then, sideways at 2 m/s."""
    rng = np.random.default_rng(5)
    body = rng.uniform([-1.0, -1.0, -0.5], [1.0, 1.0, 0.5], (15, 3))
    t = (drive.gt_t_ns - drive.gt_t_ns[0]) / 1e9
    T3 = drive.gt_poses[np.searchsorted(t, 3.0)]
    start = T3[:3, 3] + T3[:3, :3] @ np.array([14.0, 4.0, 0.5])
    frames = []
    for frame, T, t_s in zip(drive.frames, drive.gt_poses, t, strict=True):
        if t_s < 3.0:
            frames.append(frame)
            continue
        points = start + np.array([0.0, -2.0, 0.0]) * (t_s - 3.0) + body
        pc = transform_points(se3_inv(T @ drive.T_body_camera), points)
        ahead = pc[:, 2] > 1.0
        ids = np.r_[frame.track_ids, 100_000 + np.flatnonzero(ahead)]
        xy = np.vstack([frame.xy, pc[ahead, :2] / pc[ahead, 2:]])
        frames.append(FeatureFrame(frame.t_ns, ids.astype(np.int64), xy))
    return frames


def test_the_causal_vio_holds_past_a_crossing_vehicle_only_with_the_rejection() -> None:
    drive = make_drive(car_motion(1, static_s=2.0), seconds=8.0, camera_hz=20, **NOISE)
    frames = _with_crossing_vehicle(drive)
    ates = {}
    for threshold in (0.0, 0.006):
        params = CAUSAL.model_copy(update={"window_outlier_threshold": threshold})
        vio = estimate_trajectory(drive.imu, frames, drive.T_body_camera, params)
        gt = drive.gt_poses[np.searchsorted(drive.gt_t_ns, vio.t_ns)]
        ates[threshold] = ate(vio.T_world_body[:, :3, 3], gt[:, :3, 3])
    assert ates[0.0] > 0.5  # the crossing vehicle pulls the window off by metres
    assert ates[0.006] < 0.1  # with it rejected the drive holds (0.022 m without the vehicle)


def test_a_causal_solve_that_jumps_a_keyframe_metres_from_its_prediction_restarts() -> None:
    graph = VisualInertialGraph(VioParams(causal_output=True), T_BODY_CAMERA)
    tight6 = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    tight3 = gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)
    empty = np.zeros(0, np.int64), np.zeros((0, 2))
    for k in range(2):
        queued = np.eye(4)
        queued[0, 3] = 0.5 * k
        solved = queued.copy()
        solved[0, 3] += 40.0 * k  # 40 m in 0.1 s: 400 m/s, at a sane velocity
        graph.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(solved), tight6))
        graph.add(gtsam.PriorFactorVector(V(k), np.array([5.0, 0, 0]) * k, tight3))
        graph.add(gtsam.PriorFactorConstantBias(B(k), gtsam.imuBias.ConstantBias(), tight6))
        graph.insert(X(k), gtsam.Pose3(queued), 0.1 * k)
        graph.insert(V(k), np.array([5.0, 0, 0]) * k, 0.1 * k)
        graph.insert(B(k), gtsam.imuBias.ConstantBias(), 0.1 * k)
        graph.observe(k, 0.1 * k, FeatureFrame(k * 100_000_000, *empty), {})
        estimate = graph.update()
    assert graph.runaways == 1
    assert np.allclose(estimate.atPose3(X(1)).translation(), [0.5, 0.0, 0.0])
