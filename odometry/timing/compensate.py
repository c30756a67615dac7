"""Both offsets from one log, and the log re-stamped so that its sensors share one clock.

:func:`compensate_time_offsets` is the labeler's one call before odometry and extraction. The
camera-IMU offset comes first (the front end's features against the gyro); the camera's stamps
corrected by it (where it is observable), a Doppler-free VIO gives the attitude and biases with
which the IMU's velocity changes are integrated, and the radar's Doppler is aligned with those
(:mod:`odometry.timing.radar`; the VIO's velocity, which follows the camera's clock, is not
used, so the radar's offset is estimated also where the camera's is not). The re-stamped log
keeps the radar's stamps (the label shard's pair stamps stay the log's, so shards still match
the log and its truth) and moves the others onto the radar's clock: the IMU (and GNSS) by
``+tr``, the images by ``tr − td``. An offset the data cannot tell is not applied.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from odometry.pipeline.errors import OdometryInputError
from odometry.pipeline.features import log_images, track_images
from odometry.pipeline.radar_inputs import radar_evidence
from odometry.timing.camera import estimate_camera_offset
from odometry.timing.radar import estimate_radar_offset
from odometry.timing.records import OffsetEstimate, TimeOffsets, unobservable
from odometry.vio import FeatureFrame, VioError, estimate_trajectory
from shared.logs import DriveLog, LogError

if TYPE_CHECKING:
    from odometry.settings import OdometrySettings


def compensate_time_offsets(
    log: DriveLog, settings: OdometrySettings
) -> tuple[DriveLog, TimeOffsets | None]:
    """``log`` re-stamped by its estimated offsets, and the estimates; ``(log, None)`` when
    ``settings.time_offsets.enabled`` is off.

    Raises:
        OdometryInputError: the log lacks the calibration or the IMU.
    """
    if not settings.time_offsets.enabled:
        return log, None
    offsets = estimate_time_offsets(log, settings)
    return apply_time_offsets(log, offsets), offsets


def estimate_time_offsets(log: DriveLog, settings: OdometrySettings) -> TimeOffsets:
    """The camera-IMU and radar-IMU offsets of ``log`` (see the module docstring).

    Raises:
        OdometryInputError: the log lacks the calibration or has fewer than 2 IMU samples.
    """
    source = str(log.path)
    if len(log.imu) < 2:
        raise OdometryInputError(f"{source}: {len(log.imu)} IMU samples; offsets need the IMU")
    try:
        calibration = log.calibration
    except LogError as err:
        raise OdometryInputError(str(err)) from err
    bound = settings.time_offsets.bound_ms * 1e6
    max_std = settings.time_offsets.max_std_ms * 1e6
    radar_max_std = settings.time_offsets.radar_max_std_ms * 1e6
    images, period_ns = log_images(log)
    frames = track_images(
        images, calibration, settings.vio.keyframe_interval_s, settings.tracker, None, source,
        period_ns,
    )  # fmt: skip
    camera = estimate_camera_offset(frames, log.imu, calibration.T_body_camera, bound, max_std)
    td = camera.applied_ns()
    in_imu_time = [FeatureFrame(f.t_ns - td, f.track_ids, f.xy) for f in frames]
    vio_params = settings.vio.model_copy(update={"covariances": False})
    try:
        vio = estimate_trajectory(log.imu, in_imu_time, calibration.T_body_camera, vio_params,
                                  (), source)  # fmt: skip
    except VioError as err:
        return TimeOffsets(camera, unobservable(f"no Doppler-free VIO: {err}"))
    radar: OffsetEstimate
    if len(log.radar) < 2:
        radar = unobservable(f"{len(log.radar)} radar frames")
    else:
        evidence = radar_evidence(log.radar, log.imu, calibration)
        radar = estimate_radar_offset(
            np.array([f.t_ns for f in log.radar], np.int64), evidence.ego, vio, log.imu,
            calibration.T_body_radar, bound, radar_max_std, settings.doppler_sigma_floor,
            gravity=settings.vio.imu.gravity,
        )  # fmt: skip
    return TimeOffsets(camera, radar)


def apply_time_offsets(log: DriveLog, offsets: TimeOffsets) -> DriveLog:
    """``log`` on the radar's clock: IMU and GNSS stamps ``+tr``, image stamps ``tr − td``, the
    radar's unchanged (the applied offsets; the log itself when both are 0). A log read without
    its images gets them read here, since streamed images keep their file stamps."""
    td, tr = offsets.camera.applied_ns(), offsets.radar.applied_ns()
    if td == 0 and tr == 0:
        return log
    images = log.images or list(log_images(log)[0])
    return replace(
        log,
        imu=replace(log.imu, t_ns=np.asarray(log.imu.t_ns, np.int64) + tr),
        images=[replace(f, t_ns=f.t_ns + tr - td) for f in images],
        gnss=[replace(g, t_ns=g.t_ns + tr) for g in log.gnss],
    )
