"""Tiny sources written by the tests: ROS 1 bags and rosbag2 folders (rosbags' writers) and
EuRoC folders, with a TI-style radar cloud (x, y, z, intensity, velocity; 32-byte points)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from shared.logs.rotation import matrix_to_quaternion

NS = 1_000_000_000
T0 = 1_600_000_000 * NS
#: body -> radar: 10 cm forward, yawed 90 degrees (x_radar = y_body)
T_BODY_RADAR = np.array(
    [[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.2], [0, 0, 0, 1]]
)
#: body -> camera optical frame (z forward = x body)
T_BODY_CAMERA = np.array(
    [[0.0, 0.0, 1.0, 0.05], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.1], [0, 0, 0, 1]]
)


def radar_points(k: int, n: int = 12) -> np.ndarray:
    """(n, 5) x, y, z, intensity, velocity of scan ``k`` (distinct, known values)."""
    rng = np.random.default_rng(k)
    pts = rng.uniform(-5, 5, (n, 5)).astype(np.float32)
    pts[:, 0] = rng.uniform(2, 20, n)
    return pts


def imu_values(i: int) -> tuple[np.ndarray, np.ndarray]:
    """(accel, gyro) of sample ``i``."""
    return np.array([0.1 * i % 1.0, 0.2, 9.81]), np.array([0.01, -0.02, 0.001 * (i % 7)])


def jpeg(k: int) -> bytes:
    image = np.full((24, 32), 10 * k % 250, np.uint8)
    return bytes(cv2.imencode(".jpg", image)[1])


@dataclass
class BagSpec:
    """What a test bag holds; every stream on by default (1.2 s, 200 Hz IMU, 10 Hz others)."""

    seconds: float = 1.2
    imu_topics: tuple[str, ...] = ("/imu/data",)
    image: str | None = "compressed"  # compressed, raw, or None
    image_encoding: str = "rgb8"
    camera_info: bool = True
    radar: bool = True
    radar_fields: tuple[str, ...] = ("x", "y", "z", "intensity", "velocity")
    radar_stamped: bool = True
    radar_frame: str = "radar_link"
    trigger: bool = False
    tf: bool = True
    extra: list[tuple[str, str, int, Any]] = field(default_factory=list)


def _header(T: dict[str, Any], t_ns: int, frame: str, ros1: bool) -> Any:
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // NS, nanosec=t_ns % NS)
    if ros1:
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def messages(ts: Typestore, spec: BagSpec, ros1: bool) -> list[tuple[str, str, int, Any]]:
    """(topic, type, bag time, message) of every message of ``spec``, in bag order."""
    T = ts.types
    out: list[tuple[str, str, int, Any]] = []
    vec, quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]

    def h(t: int, frame: str) -> Any:
        return _header(T, t, frame, ros1)

    for i in range(int(spec.seconds * 200)):
        t = T0 + i * 5_000_000
        accel, gyro = imu_values(i)
        for topic in spec.imu_topics:
            msg = T["sensor_msgs/msg/Imu"](
                header=h(t, "imu_link"),
                orientation=quat(0.0, 0.0, 0.0, 1.0),
                orientation_covariance=np.r_[-1.0, np.zeros(8)],
                angular_velocity=vec(*gyro),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vec(*accel),
                linear_acceleration_covariance=np.zeros(9),
            )
            out.append((topic, "sensor_msgs/msg/Imu", t + 1_000_000, msg))
    if spec.tf:
        out.append(("/tf_static", "tf2_msgs/msg/TFMessage", T0, _tf(ts, ros1)))
    for k in range(int(spec.seconds * 10)):
        t = T0 + 2_000_000 + k * 100_000_000
        if spec.image == "compressed":
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=h(t, "cam_optical"), format="jpeg", data=np.frombuffer(jpeg(k), np.uint8)
            )
            out.append(("/cam/image/compressed", "sensor_msgs/msg/CompressedImage", t, msg))
        elif spec.image == "raw":
            pixels = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3) + k
            msg = T["sensor_msgs/msg/Image"](
                header=h(t, "cam_optical"),
                height=6,
                width=8,
                encoding=spec.image_encoding,
                is_bigendian=0,
                step=24,
                data=pixels.reshape(-1),
            )
            out.append(("/cam/image_raw", "sensor_msgs/msg/Image", t, msg))
        if spec.camera_info and spec.image:
            out.append(("/cam/camera_info", "sensor_msgs/msg/CameraInfo", t, _info(ts, t, ros1)))
        if spec.radar:
            stamp = t + 50_000_000 if spec.radar_stamped else 0
            cloud = _cloud(ts, stamp, radar_points(k), spec.radar_fields, ros1, spec.radar_frame)
            if spec.trigger:
                trig = h(t + 50_000_000, "")
                out.append(("/radar/trigger", "std_msgs/msg/Header", t + 50_000_000, trig))
            out.append(("/ti/points", "sensor_msgs/msg/PointCloud2", t + 70_000_000, cloud))
    out.extend(spec.extra)
    return sorted(out, key=lambda m: m[2])


def _tf(ts: Typestore, ros1: bool) -> Any:
    T = ts.types

    items = []
    for child, M in (("cam_optical", T_BODY_CAMERA), ("radar_link", T_BODY_RADAR)):
        q = matrix_to_quaternion(M[:3, :3])
        items.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=_header(T, T0, "imu_link", ros1),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](*M[:3, 3]),
                    rotation=T["geometry_msgs/msg/Quaternion"](*q),
                ),
            )
        )
    return T["tf2_msgs/msg/TFMessage"](transforms=items)


def _info(ts: Typestore, t: int, ros1: bool) -> Any:
    T = ts.types
    K = np.array([30.0, 0, 16, 0, 30.0, 12, 0, 0, 1])
    roi = T["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False)
    names = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
    values = (np.array([0.1, -0.01, 0, 0, 0]), K, np.eye(3).reshape(-1), np.zeros(12))
    return T["sensor_msgs/msg/CameraInfo"](
        header=_header(T, t, "cam_optical", ros1),
        height=24,
        width=32,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **dict(zip(names, values, strict=True)),
    )


def _cloud(
    ts: Typestore, t: int, pts: np.ndarray, names: tuple[str, ...], ros1: bool, frame: str
) -> Any:
    T = ts.types
    offsets = [0, 4, 8, 16, 20][: len(names)]  # TI: 4 bytes of padding after z, 32-byte points
    fields = [
        T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=7, count=1)
        for n, o in zip(names, offsets, strict=True)
    ]
    buf = np.zeros((len(pts), 32), np.uint8)
    for col, o in enumerate(offsets):
        buf[:, o : o + 4] = pts[:, col].astype("<f4").view(np.uint8).reshape(-1, 4)
    return T["sensor_msgs/msg/PointCloud2"](
        header=_header(T, t, frame, ros1),
        height=1,
        width=len(pts),
        fields=fields,
        is_bigendian=False,
        point_step=32,
        row_step=32 * len(pts),
        data=buf.reshape(-1),
        is_dense=True,
    )


def write_bag1(path: Path, spec: BagSpec) -> Path:
    """A ROS 1 bag of ``spec`` (rosbags' writer, ROS 1 Noetic types)."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # Noetic's store lacks tf2_msgs
        text = "geometry_msgs/TransformStamped[] transforms"
        ts.register(get_types_from_msg(text, "tf2_msgs/msg/TFMessage"))
    _write(Writer1(path), ts, spec, True, ts.serialize_ros1)
    return path


def write_bag2(path: Path, spec: BagSpec, storage: StoragePlugin = StoragePlugin.SQLITE3) -> Path:
    """A rosbag2 folder of ``spec`` (rosbags' writer, ROS 2 Humble types)."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    _write(Writer2(path, version=8, storage_plugin=storage), ts, spec, False, ts.serialize_cdr)
    return path


def _write(
    writer: Any, ts: Typestore, spec: BagSpec, ros1: bool, encode: Callable[..., Any]
) -> None:
    with writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, t, msg in messages(ts, spec, ros1):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, encode(msg, msgtype))


# --- EuRoC ------------------------------------------------------------------------------------
EUROC_T_B_IMU = np.eye(4)
EUROC_T_B_CAM = np.array(
    [[0.0, -1.0, 0.0, -0.02], [1.0, 0.0, 0.0, -0.06], [0.0, 0.0, 1.0, 0.01], [0, 0, 0, 1]]
)


def _matrix_yaml(M: np.ndarray) -> str:
    return "  cols: 4\n  rows: 4\n  data: [" + ", ".join(f"{v:.6f}" for v in M.reshape(-1)) + "]\n"


def write_euroc(
    root: Path, seconds: float = 1.0, truth: bool = True, imu_extra_s: float = 0.5
) -> Path:
    """A EuRoC folder: 200 Hz IMU from ``imu_extra_s`` before the 20 Hz camera, PNGs, truth."""
    mav = root / "mav0"
    (mav / "imu0").mkdir(parents=True)
    (mav / "cam0" / "data").mkdir(parents=True)
    (mav / "imu0" / "sensor.yaml").write_text(
        "%YAML:1.0\nsensor_type: imu\nT_BS:\n" + _matrix_yaml(EUROC_T_B_IMU) + "rate_hz: 200\n"
    )
    (mav / "cam0" / "sensor.yaml").write_text(
        "%YAML:1.0\nsensor_type: camera\nT_BS:\n"
        + _matrix_yaml(EUROC_T_B_CAM)
        + "rate_hz: 20\nresolution: [32, 24]\ncamera_model: pinhole\n"
        "intrinsics: [30.0, 31.0, 16.0, 12.0]\ndistortion_model: radial-tangential\n"
        "distortion_coefficients: [-0.28, 0.07, 0.0002, 0.00002]\n"
    )
    rows = ["#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z"]
    start = T0 - int(imu_extra_s * NS)
    for i in range(int((seconds + imu_extra_s) * 200) + 1):
        accel, gyro = imu_values(i)
        rows.append(
            ",".join([str(start + i * 5_000_000), *(repr(float(v)) for v in (*gyro, *accel))])
        )
    (mav / "imu0" / "data.csv").write_text("\n".join(rows) + "\n")
    cams = ["#timestamp [ns],filename"]
    for k in range(int(seconds * 20)):
        t = T0 + k * 50_000_000
        image = np.full((24, 32), 5 * k, np.uint8)
        cv2.imwrite(str(mav / "cam0" / "data" / f"{t}.png"), image)
        cams.append(f"{t},{t}.png")
    (mav / "cam0" / "data.csv").write_text("\n".join(cams) + "\n")
    if truth:
        gt = mav / "state_groundtruth_estimate0"
        gt.mkdir()
        lines = ["#timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, v_x, v_y, v_z"]
        for i in range(int(seconds * 200)):
            t = T0 + i * 5_000_000
            lines.append(f"{t},{0.01 * i},0.0,1.0,1.0,0.0,0.0,0.0,0.1,0.0,0.0")
        (gt / "data.csv").write_text("\n".join(lines) + "\n")
    return root
