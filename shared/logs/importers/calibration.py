"""Extrinsics and intrinsics a source carries, and the calibration YAML that overrides them.

The YAML (``--calibration``) may hold any of::

    T_body_radar: [[r11, r12, r13, tx], ..., [0, 0, 0, 1]]   # or 16 numbers, row-major
    T_body_camera: {translation: [x, y, z], quaternion: [x, y, z, w]}
    camera: {width: 752, height: 480, intrinsics: [fx, fy, cx, cy],   # or K: 9 numbers
             distortion_model: plumb_bob, D: [k1, k2, p1, p2, k3]}
    topics: {imu: /imu0, radar: /radar/scan}

and the keys of christopherdoer/rio's calibration files (``l_b_r_x`` .. ``q_b_r_w``, the body
to radar transform, and ``topic_imu``/``topic_radar_scan``). Body is the IMU's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shared.logs.errors import LogError
from shared.logs.importers.errors import ImportNotFoundError, ImportSourceError
from shared.logs.records import CameraInfo
from shared.logs.rotation import quaternion_to_matrix
from shared.logs.topics import CAMERA_FRAME

_RIO_TOPICS = {"topic_imu": "imu", "topic_radar_scan": "radar"}
_RIO_TRANSLATION = ("l_b_r_x", "l_b_r_y", "l_b_r_z")
_RIO_QUATERNION = ("q_b_r_x", "q_b_r_y", "q_b_r_z", "q_b_r_w")


@dataclass(frozen=True)
class SourceCalibration:
    """What is known of a source's geometry; None where the source does not say."""

    T_body_camera: np.ndarray | None = None
    T_body_radar: np.ndarray | None = None
    camera: CameraInfo | None = None
    topics: dict[str, str] = field(default_factory=dict)

    def over(self, base: SourceCalibration) -> SourceCalibration:
        """This calibration, falling back on ``base`` for what it does not give."""
        return SourceCalibration(
            self.T_body_camera if self.T_body_camera is not None else base.T_body_camera,
            self.T_body_radar if self.T_body_radar is not None else base.T_body_radar,
            self.camera if self.camera is not None else base.camera,
            {**base.topics, **self.topics},
        )


def read_bounded(path: Path, max_bytes: int, what: str) -> bytes:
    """The bytes of a file of at most ``max_bytes``, checked before it is read."""
    try:
        size = path.stat().st_size
    except FileNotFoundError as err:
        raise ImportNotFoundError(f"{path}: no {what} there") from err
    if size > max_bytes:
        raise ImportSourceError(f"{path}: {what} of {size} bytes is over the {max_bytes} bound")
    with path.open("rb") as f:
        return f.read(max_bytes + 1)[:max_bytes]


def load_yaml(path: Path, max_bytes: int) -> dict[str, Any]:
    """A bounded YAML mapping; OpenCV's ``%YAML:1.0`` first line (EuRoC, Kalibr) is skipped."""
    text = read_bounded(path, max_bytes, "YAML file").decode("utf-8", "replace")
    if text.startswith("%YAML:"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ImportSourceError(f"{path}: not YAML: {err}") from err
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ImportSourceError(f"{path}: the YAML is a {type(doc).__name__}, not a mapping")
    return doc


def numbers(value: Any, size: int, where: str) -> np.ndarray:
    """``size`` finite float64s from a YAML list (nested lists flattened)."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ImportSourceError(f"{where}: not a list of numbers: {err}") from err
    if arr.size != size or not np.isfinite(arr).all():
        raise ImportSourceError(f"{where}: {arr.size} values, want {size} finite numbers")
    return arr


def rigid(translation: np.ndarray, quaternion_xyzw: np.ndarray, where: str) -> np.ndarray:
    """A 4x4 transform from a translation and an (x, y, z, w) quaternion."""
    T = np.eye(4)
    try:
        T[:3, :3] = quaternion_to_matrix(quaternion_xyzw)
    except ValueError as err:
        raise ImportSourceError(f"{where}: {err}") from err
    T[:3, 3] = translation
    return T


def check_rigid(T: np.ndarray, where: str) -> np.ndarray:
    """``T`` when it is a rigid transform (rotation within 1e-6, last row 0 0 0 1)."""
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0, 0, 0, 1])
        or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
        or np.linalg.det(R) < 0
    ):
        raise ImportSourceError(f"{where}: not a rigid transform")
    return T


def _transform(value: Any, where: str) -> np.ndarray:
    if isinstance(value, dict):
        if "data" in value:  # OpenCV/EuRoC matrix: {rows, cols, data}
            return check_rigid(numbers(value["data"], 16, where).reshape(4, 4), where)
        t = numbers(value.get("translation"), 3, f"{where}.translation")
        q = numbers(value.get("quaternion"), 4, f"{where}.quaternion")
        return rigid(t, q, where)
    return check_rigid(numbers(value, 16, where).reshape(4, 4), where)


def camera_info(doc: dict[str, Any], where: str, t_ns: int = 0) -> CameraInfo:
    """CameraInfo from ``width``/``height`` (or ``resolution``), ``K`` or ``intrinsics``
    (fx, fy, cx, cy), ``D`` (or ``distortion_coefficients``) and ``distortion_model``."""
    try:
        width, height = (
            (int(doc["width"]), int(doc["height"]))
            if "width" in doc
            else (int(doc["resolution"][0]), int(doc["resolution"][1]))
        )
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise ImportSourceError(f"{where}: no width/height or resolution: {err}") from err
    if "K" in doc:
        K = numbers(doc["K"], 9, f"{where}.K").reshape(3, 3)
    else:
        fx, fy, cx, cy = numbers(doc.get("intrinsics"), 4, f"{where}.intrinsics")
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    raw_d = doc.get("D", doc.get("distortion_coefficients", []))
    D = numbers(raw_d, len(raw_d) if isinstance(raw_d, list) else -1, f"{where}.D")
    model = str(doc.get("distortion_model", "plumb_bob"))
    if model in ("radial-tangential", "radtan"):  # EuRoC/Kalibr names for ROS's plumb_bob
        model = "plumb_bob"
        D = np.concatenate([D, np.zeros(max(0, 5 - len(D)))])
    elif model in ("equidistant", "fisheye"):
        model = "equidistant"
    try:
        return CameraInfo(t_ns, width, height, K, D, model, CAMERA_FRAME)
    except LogError as err:
        raise ImportSourceError(f"{where}: {err}") from err


def read_calibration(path: Path, max_bytes: int) -> SourceCalibration:
    """The calibration YAML at ``path`` (see the module docstring)."""
    doc = load_yaml(path, max_bytes)
    topics = {role: str(doc[key]) for key, role in _RIO_TOPICS.items() if key in doc}
    raw_topics = doc.get("topics", {})
    if not isinstance(raw_topics, dict):
        raise ImportSourceError(f"{path}: topics is not a mapping of role to topic")
    topics.update({str(k): str(v) for k, v in raw_topics.items()})
    T_radar = (
        _transform(doc["T_body_radar"], f"{path}: T_body_radar") if "T_body_radar" in doc else None
    )
    if T_radar is None and all(k in doc for k in _RIO_TRANSLATION + _RIO_QUATERNION):
        t = numbers([doc[k] for k in _RIO_TRANSLATION], 3, f"{path}: l_b_r")
        q = numbers([doc[k] for k in _RIO_QUATERNION], 4, f"{path}: q_b_r")
        T_radar = rigid(t, q, f"{path}: q_b_r")
    T_camera = (
        _transform(doc["T_body_camera"], f"{path}: T_body_camera")
        if "T_body_camera" in doc
        else None
    )
    camera = None
    if "camera" in doc:
        if not isinstance(doc["camera"], dict):
            raise ImportSourceError(f"{path}: camera is not a mapping")
        camera = camera_info(doc["camera"], f"{path}: camera")
    if T_radar is None and T_camera is None and camera is None and not topics:
        raise ImportSourceError(
            f"{path}: no calibration found (keys: {', '.join(sorted(map(str, doc))) or 'none'}); "
            "expected T_body_radar, T_body_camera, camera or topics"
        )
    return SourceCalibration(T_camera, T_radar, camera, topics)
