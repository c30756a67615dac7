"""ROS 2 messages as a vehicle publishes them (rosbags' CDR serializer, Jazzy types), written as
rosbag2 splits (rosbags' writer, MCAP storage) or put on Zenoh as rmw_zenoh publishes them."""

from __future__ import annotations

import shutil
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zenoh
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from edge_agent.rmw_zenoh import encode_attachment_map, topic_key

NS = 1_000_000_000
T0 = 1_766_000_000 * NS
IMU_TOPIC, RADAR_TOPIC, TF_TOPIC = "/vehicle/imu", "/vehicle/radar/points", "/tf_static"
IMAGE_TOPIC, INFO_TOPIC = "/vehicle/cam/image/compressed", "/vehicle/cam/camera_info"
#: The mapping a vehicle gives (edge.ros2_topics): its topics to the contract's roles.
MAPPING = {"imu": IMU_TOPIC, "radar": RADAR_TOPIC, "tf": TF_TOPIC, "image": IMAGE_TOPIC,
           "camera_info": INFO_TOPIC}  # fmt: skip
#: body (imu_link) -> radar_link: 1.5 m forward; -> cam_optical: 0.5 m up
RADAR_X, CAMERA_Z = 1.5, 0.5


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    return get_typestore(Stores.ROS2_JAZZY)


def _header(t_ns: int, frame: str) -> Any:
    T = typestore().types
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // NS, nanosec=t_ns % NS)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def jpeg(k: int) -> bytes:
    return bytes(cv2.imencode(".jpg", np.full((24, 32), 10 * k % 250, np.uint8))[1])


def imu(t_ns: int, i: int) -> Any:
    T = typestore().types
    vec = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](
        header=_header(t_ns, "imu_link"),
        orientation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
        orientation_covariance=np.r_[-1.0, np.zeros(8)],
        angular_velocity=vec(0.01, -0.02, 0.001 * (i % 7)),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(0.1 * (i % 10), 0.2, 9.81),
        linear_acceleration_covariance=np.zeros(9),
    )


def cloud(t_ns: int, k: int, n: int = 8) -> Any:
    """A radar scan with x, y, z, velocity fields (16-byte points)."""
    T = typestore().types
    names = ("x", "y", "z", "velocity")
    fields = [
        T["sensor_msgs/msg/PointField"](name=name, offset=4 * i, datatype=7, count=1)
        for i, name in enumerate(names)
    ]
    pts = np.random.default_rng(k).uniform(1, 20, (n, 4)).astype("<f4")
    return T["sensor_msgs/msg/PointCloud2"](
        header=_header(t_ns, "radar_link"), height=1, width=n, fields=fields,
        is_bigendian=False, point_step=16, row_step=16 * n,
        data=pts.view(np.uint8).reshape(-1), is_dense=True,
    )  # fmt: skip


def tf_static(t_ns: int) -> Any:
    T = typestore().types
    items = [
        T["geometry_msgs/msg/TransformStamped"](
            header=_header(t_ns, "imu_link"),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](*xyz),
                rotation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
            ),
        )
        for child, xyz in (("radar_link", (RADAR_X, 0, 0)), ("cam_optical", (0, 0, CAMERA_Z)))
    ]
    return T["tf2_msgs/msg/TFMessage"](transforms=items)


def image(t_ns: int, k: int) -> Any:
    T = typestore().types
    data = np.frombuffer(jpeg(k), np.uint8)
    return T["sensor_msgs/msg/CompressedImage"](
        header=_header(t_ns, "cam_optical"), format="jpeg", data=data
    )


def camera_info(t_ns: int) -> Any:
    T = typestore().types
    K = np.array([30.0, 0, 16, 0, 30.0, 12, 0, 0, 1])
    return T["sensor_msgs/msg/CameraInfo"](
        header=_header(t_ns, "cam_optical"), height=24, width=32, distortion_model="plumb_bob",
        d=np.zeros(5), k=K, r=np.eye(3).reshape(-1), p=np.zeros(12), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False),
    )  # fmt: skip


IMU_TYPE, CLOUD_TYPE, TF_TYPE = (
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/PointCloud2",
    "tf2_msgs/msg/TFMessage",
)
IMAGE_TYPE, INFO_TYPE = "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo"


def drive(start_ns: int, seconds: float, tf: bool) -> list[tuple[str, str, int, Any]]:
    """(topic, type, time, message) of a drive: IMU 100 Hz, radar and camera (JPEG and
    camera_info) 10 Hz, TF first if ``tf``."""
    out: list[tuple[str, str, int, Any]] = []
    if tf:
        out.append((TF_TOPIC, TF_TYPE, start_ns, tf_static(start_ns)))
    for i in range(int(seconds * 100)):
        t = start_ns + 1_000_000 + i * 10_000_000
        out.append((IMU_TOPIC, IMU_TYPE, t, imu(t, i)))
    for k in range(int(seconds * 10)):
        t = start_ns + 5_000_000 + k * 100_000_000
        out.append((RADAR_TOPIC, CLOUD_TYPE, t, cloud(t, k)))
        out.append((IMAGE_TOPIC, IMAGE_TYPE, t + 1000, image(t + 1000, k)))
        out.append((INFO_TOPIC, INFO_TYPE, t + 1000, camera_info(t + 1000)))
    return sorted(out, key=lambda m: m[2])


def write_split(bag: Path, index: int, start_ns: int, seconds: float = 1.0) -> Path:
    """``bag/<bag name>_<index>.mcap`` as ``ros2 bag record -s mcap`` names its splits; the
    first split holds /tf_static (latched: rosbag2 records it once)."""
    scratch = bag.parent / f".scratch-{bag.name}-{index}"
    with Writer(scratch, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, t, msg in drive(start_ns, seconds, tf=index == 0):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=typestore())
            writer.write(conns[topic], t, typestore().serialize_cdr(msg, msgtype))
    bag.mkdir(parents=True, exist_ok=True)
    out = bag / f"{bag.name}_{index}.mcap"
    shutil.move(next(scratch.glob("*.mcap")), out)
    shutil.rmtree(scratch)
    return out


def write_metadata(bag: Path) -> Path:
    """The metadata.yaml rosbag2 writes when the bag closes (the fields adoption reads)."""
    files = sorted(p.name for p in bag.glob("*.mcap"))
    lines = ["rosbag2_bagfile_information:", "  version: 9", "  storage_identifier: mcap"]
    lines += ["  relative_file_paths:", *(f"    - {name}" for name in files)]
    path = bag / "metadata.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def attachment(seq: int, source_ns: int) -> bytes:
    """rmw_zenoh's attachment (sequence number, source timestamp, 16-byte gid)."""
    return encode_attachment_map(
        {
            b"sequence_number": str(seq).encode(),
            b"source_timestamp": str(source_ns).encode(),
            b"source_gid": bytes(range(16)),
        }
    )


def publish(
    session: zenoh.Session,
    topic: str,
    msgtype: str,
    msg: Any,
    seq: int,
    *,
    domain_id: int = 0,
    type_hash: str | None = None,
    payload: bytes | None = None,
) -> None:
    """Put one message as rmw_zenoh does: its key, CDR payload and attachment.

    With congestion control ``BLOCK`` (rmw_zenoh's for reliable publishers): under load Zenoh's
    default drops samples at the publisher, which the edge cannot see or count.
    """
    digest = type_hash or typestore().hash_rihs01(msgtype)
    data = payload if payload is not None else bytes(typestore().serialize_cdr(msg, msgtype))
    key = topic_key(domain_id, topic, msgtype, digest)
    session.put(key, data, attachment=attachment(seq, T0 + seq),
                congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
