"""Running the KLT front end over a log's images at the back end's keyframe rate."""

from __future__ import annotations

from collections.abc import Sequence

from odometry.frontend import KltTracker, TrackerParams
from odometry.pipeline.errors import OdometryInputError
from odometry.pipeline.radar_inputs import RadarEvidence
from odometry.vio import FeatureFrame
from shared.logs import Calibration, ImageFrame, LogError


def track_images(
    images: Sequence[ImageFrame],
    calibration: Calibration,
    interval_s: float,
    params: TrackerParams | None = None,
    radar: RadarEvidence | None = None,
    source: str = "log",
) -> list[FeatureFrame]:
    """Feature frames of the images at least ``interval_s`` apart (the others are not decoded).

    An undecodable image becomes a blind frame rather than an error, so one broken JPEG does
    not lose the log.

    Raises:
        OdometryInputError: image times are not increasing.
    """
    tracker = KltTracker(calibration.camera, params)
    frames: list[FeatureFrame] = []
    last = None
    step = interval_s * 1e9
    period = _period(images)
    for image in images:
        if last is not None and image.t_ns <= last:
            raise OdometryInputError(f"{source}: image times are not increasing at {image.t_ns}")
        if frames and image.t_ns - frames[-1].t_ns < step - 0.5 * period:
            last = image.t_ns
            continue
        last = image.t_ns
        try:
            gray = image.decode(grayscale=True)
        except LogError:
            frames.append(FeatureFrame.empty(image.t_ns))
            continue
        mask = radar.dynamic_mask(image.t_ns, calibration) if radar is not None else None
        frames.append(tracker.track(image.t_ns, gray, mask))
    return frames


def _period(images: Sequence[ImageFrame]) -> float:
    if len(images) < 2:
        return 0.0
    return (images[-1].t_ns - images[0].t_ns) / (len(images) - 1)
