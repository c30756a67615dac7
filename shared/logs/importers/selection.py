"""Which source topic plays which role: the ``--map`` flags, else the message types."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

from shared.logs.importers.errors import ImportSourceError

IMU: Final = "sensor_msgs/msg/Imu"
IMAGE: Final = "sensor_msgs/msg/Image"
COMPRESSED: Final = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO: Final = "sensor_msgs/msg/CameraInfo"
POINTCLOUD: Final = "sensor_msgs/msg/PointCloud2"
TF: Final = "tf2_msgs/msg/TFMessage"
HEADER: Final = "std_msgs/msg/Header"
ROLE_TYPES: Final[dict[str, tuple[str, ...]]] = {
    "imu": (IMU,),
    "image": (IMAGE, COMPRESSED),
    "camera_info": (CAMERA_INFO,),
    "radar": (POINTCLOUD,),
    "tf": (TF,),
}


@dataclass(frozen=True)
class TopicChoice:
    """The source topics of each role (None where the source has none); tf may be several."""

    imu: str
    image: str | None
    camera_info: str | None
    radar: str | None
    tf: tuple[str, ...]

    def by_role(self) -> dict[str, str]:
        roles = {"imu": self.imu, "image": self.image, "camera_info": self.camera_info}
        roles["radar"] = self.radar
        out = {role: topic for role, topic in roles.items() if topic is not None}
        if self.tf:
            out["tf_static"] = ", ".join(self.tf)
        return out


def _listing(found: Mapping[str, str]) -> str:
    return "; ".join(f"{t} ({m})" for t, m in sorted(found.items())) or "no topics"


def _namespace(topic: str) -> str:
    return topic.rsplit("/", 1)[0]


def choose_topics(source: str, found: Mapping[str, str], mapped: Mapping[str, str]) -> TopicChoice:
    """Roles from ``found`` (topic to message type) and the user's ``mapped`` (role to topic).

    ImportSourceError listing every topic found when the IMU is missing, when a role has two
    candidates, or when a mapped topic is absent or of the wrong type.
    """
    chosen: dict[str, str | None] = {}
    for role, types in ROLE_TYPES.items():
        if role == "tf":
            continue
        if role in mapped:
            topic = mapped[role]
            if topic not in found:
                raise ImportSourceError(
                    f"{source}: --map {role}={topic}: no such topic; found {_listing(found)}"
                )
            if found[topic] not in types:
                raise ImportSourceError(
                    f"{source}: --map {role}={topic}: type {found[topic]} is not "
                    f"{' or '.join(types)}"
                )
            chosen[role] = topic
            continue
        candidates = sorted(t for t, m in found.items() if m in types)
        if role == "camera_info" and len(candidates) > 1 and chosen.get("image"):
            near = [t for t in candidates if _namespace(t) == _namespace(str(chosen["image"]))]
            candidates = near if len(near) == 1 else candidates
        if len(candidates) > 1:
            raise ImportSourceError(
                f"{source}: {len(candidates)} candidate {role} topics ({', '.join(candidates)}); "
                f"choose one with --map {role}=TOPIC"
            )
        chosen[role] = candidates[0] if candidates else None
    if chosen["imu"] is None:
        raise ImportSourceError(
            f"{source}: no IMU topic ({IMU}); found {_listing(found)}; the log contract needs "
            "one (--map imu=TOPIC if it is there under another type name)"
        )
    if "tf" in mapped:
        tf = tuple(t.strip() for t in mapped["tf"].split(","))
        missing = [t for t in tf if found.get(t) != TF]
        if missing:
            raise ImportSourceError(f"{source}: --map tf: {', '.join(missing)} not {TF} topics")
    else:
        tf = tuple(sorted(t for t, m in found.items() if m == TF))
    return TopicChoice(
        str(chosen["imu"]), chosen["image"], chosen["camera_info"], chosen["radar"], tf
    )
