"""Copies of a drive log with parts changed or left out, for the labeller's failure-case tests."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from shared.logs import DriveLog, ImageFrame, ImuSeries, LogWriter


def rewritten_log(
    log: DriveLog,
    path: Path,
    *,
    imu: ImuSeries | None = None,
    image: Callable[[int, ImageFrame], bytes | None] | None = None,
    radar: Sequence[int] | None = None,
    points: Callable[[int, np.ndarray], np.ndarray] | None = None,
) -> Path:
    """Write ``log`` to ``path`` again, with the given parts replaced.

    Args:
        log: the log read back (:func:`shared.logs.read_log`).
        path: the new MCAP file.
        imu: another IMU series (None: the log's).
        image: ``(index, frame) -> JPEG bytes``, or None to drop that image (None: keep all).
        radar: the radar frames to keep, by index (None: all).
        points: ``(index, points) -> points`` of each kept radar frame (None: unchanged).

    Returns:
        ``path``.
    """
    with LogWriter(path) as w:
        w.write_tf_static(log.start_ns, log.static_transforms)
        if log.camera_info is not None:
            w.write_camera_info(log.camera_info.t_ns, log.camera_info)
        w.write_imu_batch(imu if imu is not None else log.imu)
        for i, frame in enumerate(log.images):
            data = frame.data if image is None else image(i, frame)
            if data is not None:
                w.write_image(frame.t_ns, data)
        for k in range(len(log.radar)) if radar is None else radar:
            scan = log.radar[k]
            w.write_radar(scan.t_ns, scan.points if points is None else points(k, scan.points))
    return path


def no_images(_: int, __: ImageFrame) -> None:
    """An ``image`` argument of :func:`rewritten_log` that drops every image."""
    return None
