"""rosbags message objects (ROS 1 or ROS 2) to the log's records."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from shared.logs.importers import selection as sel
from shared.logs.importers.calibration import camera_info
from shared.logs.importers.errors import ImportSourceError
from shared.logs.importers.images import encode_raw_image
from shared.logs.importers.options import ImportOptions
from shared.logs.pixels import image_size
from shared.logs.records import CameraInfo, ImuSample

_NS = 1_000_000_000


def stamp_ns(msg: Any) -> int:
    """A message's header stamp (or a bare Header's) in nanoseconds."""
    header = msg if hasattr(msg, "stamp") else msg.header
    return int(header.stamp.sec) * _NS + int(header.stamp.nanosec)


def camera_info_of(msg: Any, topic: str) -> CameraInfo:
    """The intrinsics of a rosbags CameraInfo (ROS 1 or 2), in the log's camera frame."""

    def get(name: str) -> Any:  # ROS 2 names the matrices k, d; ROS 1 K, D
        return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())

    doc = {
        "width": int(msg.width),
        "height": int(msg.height),
        "K": np.asarray(get("k"), float).tolist(),
        "D": np.asarray(get("d"), float).tolist(),
        "distortion_model": str(msg.distortion_model or "plumb_bob"),
    }
    return camera_info(doc, topic)


def image_of(msg: Any, msgtype: str, topic: str, options: ImportOptions) -> tuple[bytes, str]:
    """(bytes, format) of an Image (re-encoded) or CompressedImage (kept; JPEG or PNG only)."""
    if msgtype == sel.IMAGE:
        raw_format = options.image_format
        return encode_raw_image(msg, topic, raw_format, options.limits.image_pixels), raw_format
    data = np.asarray(msg.data, np.uint8).tobytes()
    fmt = "jpeg" if data[:2] == b"\xff\xd8" else "png" if data[:4] == b"\x89PNG" else ""
    try:
        width, height = image_size(data)
    except (ValueError, IndexError, struct.error):
        fmt = ""
        width = height = 0
    if not fmt:
        raise ImportSourceError(
            f"{topic}: compressed image of format {msg.format!r} is not JPEG or PNG (the "
            "formats the log's readers decode)"
        )
    if width * height > options.limits.image_pixels:
        raise ImportSourceError(
            f"{topic}: compressed image of {width} x {height} pixels is over the "
            f"{options.limits.image_pixels}-pixel bound"
        )
    return data, fmt


def imu_of(msg: Any, t_ns: int) -> ImuSample:
    """An IMU sample; the orientation only when the message has one (a unit quaternion whose
    covariance does not say -1, "none")."""
    a, w, q = msg.linear_acceleration, msg.angular_velocity, msg.orientation
    quat = np.array([q.x, q.y, q.z, q.w], float)
    known = float(np.asarray(msg.orientation_covariance)[0]) != -1.0
    orientation = quat if known and abs(np.linalg.norm(quat) - 1.0) < 1e-3 else None
    return ImuSample(t_ns, np.array([a.x, a.y, a.z]), np.array([w.x, w.y, w.z]), orientation)
