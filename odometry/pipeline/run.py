"""``run_odometry``: every odometry stage on one log, poses at the radar timestamps.

Stages: radar Doppler ego-velocity (velocity factors, masks of moving objects) → KLT front end
→ VIO back end (hindsight smoothing) → IMU-only dead reckoning from the VIO's first state (the
baseline) → learned inertial odometer and two-stage fusion when an odometer is given.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from odometry.fusion import fuse_inertial, fuse_positions, match_covariances
from odometry.pipeline.causal import causal_fusion
from odometry.pipeline.errors import OdometryInputError
from odometry.pipeline.features import log_images, track_images
from odometry.pipeline.radar_inputs import radar_evidence
from odometry.pipeline.vio_steps import vio_step_variance
from odometry.settings import OdometrySettings
from odometry.vio import (
    DegradedInterval,
    ImuStream,
    VelocityMeasurement,
    VioTrajectory,
    dead_reckon,
    estimate_trajectory,
    preintegration_params,
)
from odometry.vio.prior import StatePrior
from shared.geometry import interpolate_poses
from shared.logs import DriveLog, LogError

ODOMETRY_SCHEMA_VERSION = 1


@dataclass(frozen=True, eq=False)
class OdometryResult:
    """Trajectories of each method at the radar timestamps the VIO covers.

    Attributes:
        t_ns: (N,) radar timestamps.
        trajectories: method name (``imu``, ``vio``, later ``odometer``, ``fused``) →
            (N, 4, 4) ``T_world_body``.
        confidence: (N,) in [0, 1] per radar frame (of the best trajectory).
        vio: the back end's keyframe estimate.
        degraded: intervals of blind camera or IMU gaps.
        timings: seconds per stage.
    """

    t_ns: np.ndarray
    trajectories: dict[str, np.ndarray]
    confidence: np.ndarray
    vio: VioTrajectory
    degraded: tuple[DegradedInterval, ...]
    timings: dict[str, float] = field(default_factory=dict)
    schema_version: int = ODOMETRY_SCHEMA_VERSION

    @property
    def best(self) -> str:
        """The most refined method present (``fused`` > ``vio``)."""
        return "fused" if "fused" in self.trajectories else "vio"


def run_odometry(
    log: DriveLog,
    settings: OdometrySettings | None = None,
    odometer: Any = None,
    fusion_errors: str | None = None,
    prior: StatePrior | None = None,
) -> OdometryResult:
    """Run the odometry stages on ``log``.

    A log read with ``read_log(path, load_images=False)`` has its images streamed from its file
    by the front end, one at a time, with the same trajectories as a log read whole: its memory
    no longer grows with the images (see :func:`odometry.pipeline.features.log_images`).

    ``fusion_errors`` is stage (b)'s model of the inertial position error (see
    :func:`odometry.fusion.fuse_positions`; None: ``settings.fusion_errors``). ``prior`` is the
    state carried from the drive's previous segment (see
    :func:`odometry.vio.estimate_trajectory`).

    Raises:
        OdometryInputError: the log lacks IMU, calibration or radar frames.
        VioError: the back end cannot run (no camera frames, IMU gaps too long, no init).
    """
    settings = settings or OdometrySettings()
    source = str(log.path)
    timings: dict[str, float] = {}
    if len(log.imu) < 2:
        raise OdometryInputError(f"{source}: {len(log.imu)} IMU samples; odometry needs the IMU")
    if not log.radar:
        raise OdometryInputError(f"{source}: no radar frames to put poses at")
    try:
        calibration = log.calibration
    except LogError as err:
        raise OdometryInputError(str(err)) from err

    tic = time.perf_counter()
    radar = radar_evidence(
        log.radar,
        log.imu,
        calibration,
        settings.doppler_sigma_floor,
        settings.doppler_elevation_sigma_floor,
    )
    timings["radar_s"] = time.perf_counter() - tic

    tic = time.perf_counter()
    images, period_ns = log_images(log)
    frames = track_images(
        images,
        calibration,
        settings.vio.keyframe_interval_s,
        settings.tracker,
        radar if settings.use_doppler else None,
        source,
        period_ns,
    )
    timings["frontend_s"] = time.perf_counter() - tic

    tic = time.perf_counter()
    velocities = radar.velocities if settings.use_doppler else ()
    vio = estimate_trajectory(
        log.imu, frames, calibration.T_body_camera, settings.vio, velocities, source, prior
    )
    timings["vio_s"] = time.perf_counter() - tic

    radar_t = np.array([f.t_ns for f in log.radar], np.int64)
    t_ns = radar_t[(radar_t >= vio.t_ns[0]) & (radar_t <= vio.t_ns[-1])]
    if len(t_ns) < 2:
        raise OdometryInputError(f"{source}: fewer than 2 radar frames inside the VIO's span")
    trajectories = {"vio": interpolate_poses(vio.t_ns, vio.T_world_body, t_ns)}

    tic = time.perf_counter()
    trajectories["imu"] = imu_baseline(log, vio, t_ns, settings)
    timings["imu_s"] = time.perf_counter() - tic

    step_var = vio_step_variances(vio, velocities, settings)
    if odometer is not None:
        tic = time.perf_counter()
        errors = fusion_errors or settings.fusion_errors
        fused, step_var = fuse_with_odometer(log, vio, odometer, step_var, settings, errors)
        for name, positions in fused.items():
            T = vio.T_world_body.copy()
            T[:, :3, 3] = positions
            trajectories[name] = interpolate_poses(vio.t_ns, T, t_ns)
        timings["fusion_s"] = time.perf_counter() - tic
    confidence = _confidence(vio.t_ns, step_var, t_ns, settings.confidence_scale_m)
    return OdometryResult(t_ns, trajectories, confidence, vio, vio.degraded, timings)


def vio_step_variances(
    vio: VioTrajectory, velocities: Sequence[VelocityMeasurement], settings: OdometrySettings
) -> np.ndarray:
    """(K - 1, 3) variance (m², world axes) of each VIO keyframe increment: from the VIO's
    sensors and noise model, calibrated (``vio_step_model="sensors"``, see
    :mod:`odometry.pipeline.vio_steps`), or the fixed seen/blind values (``"fixed"``)."""
    if settings.vio_step_model == "sensors":
        return vio_step_variance(
            vio,
            velocities,
            settings.vio,
            settings.vio_camera_step_sigma_m,
            settings.vio_scale_drift,
            settings.vio_accel_walk,
            settings.vio_step_variance_scale,
        )
    sigma = np.where(vio.blind_steps(), settings.vio_blind_step_sigma_m, settings.vio_step_sigma_m)
    return np.repeat(sigma[:, None] ** 2, 3, axis=1)


def fuse_with_odometer(
    log: DriveLog,
    vio: VioTrajectory,
    odometer: Any,
    step_var: np.ndarray,
    settings: OdometrySettings,
    errors: str = "random_walk",
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Stages (a) and (b); the odometer's and the fused keyframe positions, and the fused
    increments' variance (K - 1, 3)."""
    out = odometer.predict(log.imu, vio.t_ns, vio.T_world_body)
    track = fuse_inertial(
        log.imu,
        vio.t_ns,
        vio.T_world_body,
        vio.velocity[0],
        vio.accel_bias,
        vio.gyro_bias,
        out.translation,
        out.covariance,
        out.usable,
        settings.vio.imu,
    )
    if settings.vio.causal_output:  # the paper's causal setting: its own stage (b)
        fused_position, fused_var = causal_fusion(log.imu, vio, out, settings)
        return {"odometer": track.position, "fused": fused_position}, fused_var
    W = step_var[:, :, None] * np.eye(3)
    gamma = np.where(out.usable[:, None, None], out.covariance, np.eye(3) * 1e2)
    if errors == "random_walk":
        # the exact model weighs each VIO increment against an inertial increment by their
        # covariances, so both must be honest: Γ is calibrated for the network's own
        # translations, not for stage (a)'s track, whose IMU factors carry the VIO's bias
        # errors (held-out car smoke 0.5, vibrating: stage (a) on the no-Doppler VIO had RTE
        # 0.26 m, on the Doppler VIO 0.03 m; random walk on it made the fused RTE 1.5x the VIO's)
        steps = np.where(out.usable[:, None], out.translation, 0.0)
        inertial = vio.positions[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, 0)])
        if settings.fusion_covariance_matching:
            W, gamma, _ = match_covariances(
                vio.positions,
                inertial,
                W,
                gamma,
                vio.blind_steps(),
                min_share=settings.fusion_min_share,
            )
            step_var = np.einsum("kii->ki", W)
        R = np.concatenate([np.eye(3)[None], gamma])  # R[k]: the increment into k
    else:
        # accumulated Γ as independent per-frame noise on stage (a)'s positions: as the log
        # goes on the odometer's weight falls
        inertial = track.position
        R = np.concatenate([np.eye(3)[None] * 1e-6, np.cumsum(gamma, axis=0)])
    fused = fuse_positions(vio.positions, inertial, W, R, errors=errors)
    net_var = np.einsum("kii->ki", gamma)
    fused_var = 1.0 / (1.0 / step_var + 1.0 / net_var)
    return {"odometer": track.position, "fused": fused.position}, fused_var


def _confidence(
    key_t_ns: np.ndarray, step_var: np.ndarray, t_ns: np.ndarray, scale_m: float
) -> np.ndarray:
    """Per radar frame, ``exp(−σ / scale)`` with σ the std (all axes) of the keyframe increment
    it lies in."""
    seg = np.clip(np.searchsorted(key_t_ns, t_ns, side="right") - 1, 0, len(step_var) - 1)
    return np.exp(-np.sqrt(step_var[seg].sum(axis=1)) / scale_m)


def imu_baseline(
    log: DriveLog, vio: VioTrajectory, t_ns: np.ndarray, settings: OdometrySettings
) -> np.ndarray:
    """IMU-only dead reckoning from the VIO's first state and bias, at ``t_ns``."""
    stream = ImuStream(log.imu, str(log.path))
    bias = gtsam.imuBias.ConstantBias(vio.accel_bias[0], vio.gyro_bias[0])
    times = np.concatenate([[vio.t_ns[0]], t_ns])
    poses = dead_reckon(
        stream,
        preintegration_params(settings.vio.imu),
        times,
        vio.T_world_body[0],
        vio.velocity[0],
        bias,
    )
    return poses[1:]
