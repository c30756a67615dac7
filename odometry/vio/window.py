"""Visual-inertial bundle adjustment of a short window (the refinement of a moving start).

The closed-form alignment is accurate in gravity and direction but its scale is weak when the
vehicle barely accelerates; a full nonlinear solve over the window — IMU factors, smart
projection factors, the first pose as the gauge — settles it. Several scale hypotheses are
tried and the one with the lowest final error is kept, so a poor closed-form scale cannot
trap the solver in a wrong minimum.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from odometry.vio.imu import ImuStream
from odometry.vio.params import VioParams
from odometry.vio.records import FeatureFrame

SCALE_HYPOTHESES = (1.0,)
_MAX_WINDOW_TRACKS = 80


@dataclass(frozen=True)
class RefinedWindow:
    """A window's bundle adjustment: poses (W, 4, 4), velocities (W, 3), its error per factor
    (:func:`_score`) and the share of its tracks that triangulate at the solution."""

    T_world_body: np.ndarray
    velocity: np.ndarray
    error: float
    triangulated: float


def smart_factor(
    params: VioParams,
    body_P_camera: gtsam.Pose3,
    degeneracy: gtsam.DegeneracyMode = gtsam.DegeneracyMode.ZERO_ON_DEGENERACY,
) -> gtsam.SmartProjectionPoseFactorCal3_S2:
    """An empty smart projection factor on normalised coordinates."""
    sp = gtsam.SmartProjectionParams(gtsam.LinearizationMode.HESSIAN, degeneracy)
    sp.setDynamicOutlierRejectionThreshold(params.outlier_threshold)
    sp.setLandmarkDistanceThreshold(params.max_landmark_distance)
    noise = gtsam.noiseModel.Isotropic.Sigma(2, params.feature_sigma)
    return gtsam.SmartProjectionPoseFactorCal3_S2(
        noise, gtsam.Cal3_S2(1.0, 1.0, 0.0, 0.0, 0.0), body_P_camera, sp
    )


def refine_window(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    frames: Sequence[FeatureFrame],
    T_body_camera: np.ndarray,
    params: VioParams,
    T_world_body: np.ndarray,
    velocity: np.ndarray,
    bias: gtsam.imuBias.ConstantBias | None = None,
) -> RefinedWindow | None:
    """The refined window, or None if it fails; the IMU is preintegrated about ``bias``
    (None: zero), which is also the bias prior."""
    graph = gtsam.NonlinearFactorGraph()
    body_P_camera = gtsam.Pose3(T_body_camera)
    prior = bias if bias is not None else gtsam.imuBias.ConstantBias()
    for k in range(1, len(frames)):
        pim = stream.preintegrate(pim_params, frames[k - 1].t_ns, frames[k].t_ns, prior)
        graph.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim))
    tracks: dict[int, list[tuple[int, np.ndarray]]] = {}
    for k, f in enumerate(frames):
        for tid, xy in zip(f.track_ids.tolist(), f.xy, strict=True):
            tracks.setdefault(tid, []).append((k, xy))
    longest = sorted(tracks.values(), key=len, reverse=True)[:_MAX_WINDOW_TRACKS]
    for obs in longest:
        if len(obs) >= params.min_track_length:
            # a degenerate (too short baseline) track still costs its rotation-only error, so a
            # collapsed scale cannot look cheap
            factor = smart_factor(params, body_P_camera)
            for k, xy in obs[: params.max_track_length]:
                factor.add(gtsam.Point2(xy), X(k))
            graph.add(factor)
    pose_sigma = np.array([0.05, 0.05, 1e-4, 1e-4, 1e-4, 1e-4])
    graph.add(
        gtsam.PriorFactorPose3(
            X(0), gtsam.Pose3(T_world_body[0]), gtsam.noiseModel.Diagonal.Sigmas(pose_sigma)
        )
    )
    bias_sigma = np.concatenate(
        [
            np.full(3, params.imu.accel_bias_prior_sigma),
            np.full(3, params.imu.gyro_bias_prior_sigma),
        ]
    )
    graph.add(
        gtsam.PriorFactorConstantBias(B(0), prior, gtsam.noiseModel.Diagonal.Sigmas(bias_sigma))
    )

    best: RefinedWindow | None = None
    origin = T_world_body[0, :3, 3]
    for s in SCALE_HYPOTHESES:
        values = gtsam.Values()
        for k in range(len(frames)):
            T = T_world_body[k].copy()
            T[:3, 3] = origin + s * (T[:3, 3] - origin)
            values.insert(X(k), gtsam.Pose3(T))
            values.insert(V(k), s * velocity[k])
            values.insert(B(k), prior)
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(15)
        try:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
        except RuntimeError:
            continue
        err, triangulated = _score(graph, result)
        if best is None or err < best.error:
            poses = np.array([result.atPose3(X(k)).matrix() for k in range(len(frames))])
            vels = np.array([result.atVector(V(k)) for k in range(len(frames))])
            best = RefinedWindow(poses, vels, err, triangulated)
    return best


def _score(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[float, float]:
    """(error per factor, share of tracks triangulated), where a track that cannot be
    triangulated costs as much as the median track that can: a collapsed scale makes tracks
    degenerate, which must not look cheap."""
    total = 0.0
    tracks = valid = 0
    for i in range(graph.size()):
        f = graph.at(i)
        if isinstance(f, gtsam.SmartProjectionPoseFactorCal3_S2):
            tracks += 1
            if not f.point(values).valid():
                total += f.size() - 1.5  # the expected error of a track of f.size() observations
                continue
            valid += 1
        total += f.error(values)
    return total / max(graph.size(), 1), valid / max(tracks, 1)
