"""ROS 1 bags and rosbag2 folders (read with rosbags) into a drive log.

Two passes: the first reads the small streams (IMU stamps, transforms, the first CameraInfo,
radar triggers, the first radar frame id), the second converts every chosen message in bag
order. Stamps are the messages' header stamps (the sensors' clock); a message stamped zero
takes its bag time moved into the header clock by the IMU's median (header − bag) offset, or,
for radar scans with ``radar_trigger``, the stamp of the latest trigger before it.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from shared.logs.errors import LogError
from shared.logs.importers import selection as sel
from shared.logs.importers.calibration import SourceCalibration
from shared.logs.importers.errors import ImportSourceError
from shared.logs.importers.options import ImportOptions, Progress
from shared.logs.importers.output import ImportedLog, TimeWindow
from shared.logs.importers.radar import RadarFields
from shared.logs.importers.rosmessages import camera_info_of, image_of, imu_of, stamp_ns
from shared.logs.records import CameraInfo
from shared.logs.transforms import StaticTransform, resolve

_NS = 1_000_000_000


@lru_cache(maxsize=1)
def cdr_typestore() -> Typestore:
    """The ROS 2 type store the radar clouds are re-serialized with."""
    return get_typestore(Stores.ROS2_HUMBLE)


@dataclass
class FirstPass:
    """What the first pass learnt of the source."""

    offsets: list[int] = field(default_factory=list)
    imu_frame: str = ""
    radar_frame: str = ""
    camera_frame: str = ""
    transforms: dict[tuple[str, str], StaticTransform] = field(default_factory=dict)
    camera: CameraInfo | None = None
    triggers_bag: list[int] = field(default_factory=list)
    triggers_stamp: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def offset_ns(self) -> int:
        """Median (header − bag time) of the IMU: bag time to the sensors' clock."""
        return int(np.median(self.offsets)) if self.offsets else 0


class RosSource:
    """An open bag (ROS 1 file or rosbag2 folder) and the choices made on it."""

    def __init__(self, path: Path, options: ImportOptions, calibration: SourceCalibration):
        self.path = path
        self.options = options
        try:
            self.reader = AnyReader([path])
            self.reader.open()
        except (AnyReaderError, OSError, ValueError, KeyError) as err:
            raise ImportSourceError(f"{path}: not a readable ROS bag: {err}") from err
        found = {c.topic: c.msgtype for c in self.reader.connections}
        mapped = {**calibration.topics, **options.topics}
        mapped = {k: v for k, v in mapped.items() if k in sel.ROLE_TYPES}
        self.topics = sel.choose_topics(str(path), found, mapped)
        trigger = options.radar_trigger
        if trigger is not None and found.get(trigger) is None:
            raise ImportSourceError(f"{path}: radar trigger topic {trigger} is not in the bag")
        self.calibration = calibration
        self.notes: list[str] = []

    def close(self) -> None:
        self.reader.close()

    def messages(self, topics: list[str]) -> Iterator[tuple[str, str, int, Any]]:
        """(topic, type, bag time, message) of ``topics`` in bag order, each bounded before it
        is deserialized."""
        limit = self.options.limits.message_bytes
        conns = [c for c in self.reader.connections if c.topic in topics]
        if not conns:  # rosbags reads every connection when given none
            return
        for conn, bag_ns, raw in self.reader.messages(connections=conns):
            if len(raw) > limit:
                raise ImportSourceError(
                    f"{self.path}: a {conn.topic} message of {len(raw)} bytes at bag time "
                    f"{bag_ns} is over the {limit}-byte bound"
                )
            try:
                msg = self.reader.deserialize(raw, conn.msgtype)
            except Exception as err:  # rosbags raises several unrelated types for bad bytes
                raise ImportSourceError(
                    f"{self.path}: undecodable {conn.topic} message at bag time {bag_ns}: {err}"
                ) from err
            yield conn.topic, conn.msgtype, int(bag_ns), msg

    def count(self, topics: list[str]) -> int:
        return sum(c.msgcount for c in self.reader.connections if c.topic in topics)

    def first_frame(self, topic: str | None) -> str:
        """The header frame id of a topic's first message ("" for none)."""
        if topic is None:
            return ""
        for *_, msg in self.messages([topic]):
            return str(msg.header.frame_id)
        return ""

    def first_pass(self) -> FirstPass:
        t = self.topics
        small = [t.imu, *t.tf, *(x for x in (t.camera_info, self.options.radar_trigger) if x)]
        facts = FirstPass(radar_frame=self.first_frame(t.radar))
        facts.camera_frame = self.first_frame(t.image) if t.camera_info is None else ""
        for topic, msgtype, bag_ns, msg in self.messages(small):
            if topic == t.imu:
                stamp = stamp_ns(msg)
                facts.imu_frame = facts.imu_frame or str(msg.header.frame_id)
                if stamp > 0:
                    facts.offsets.append(stamp - bag_ns)
            elif topic == self.options.radar_trigger:
                facts.triggers_bag.append(bag_ns)
                facts.triggers_stamp.append(stamp_ns(msg))
            elif topic == t.camera_info and facts.camera is None:
                facts.camera_frame = str(msg.header.frame_id)
                facts.camera = camera_info_of(msg, topic)
            elif msgtype == sel.TF:
                self._transforms(facts, topic, msg)
        return facts

    def _transforms(self, facts: FirstPass, topic: str, msg: Any) -> None:
        for tf in msg.transforms:
            key = (str(tf.header.frame_id), str(tf.child_frame_id))
            if key in facts.transforms:
                continue
            r, p = tf.transform.rotation, tf.transform.translation
            try:
                facts.transforms[key] = StaticTransform.from_quaternion(
                    key[0], key[1], np.array([p.x, p.y, p.z]), np.array([r.x, r.y, r.z, r.w])
                )
            except LogError as err:
                facts.notes.append(f"{topic}: transform {key[0]}->{key[1]} ignored: {err}")
                continue
            if not topic.endswith("_static"):
                facts.notes.append(
                    f"{topic}: {key[0]}->{key[1]} taken from its first message as a static "
                    "extrinsic"
                )


class Stamper:
    """The stamp each message is written with (see the module docstring)."""

    def __init__(self, facts: FirstPass, radar_topic: str | None, latency_s: float = 0.0):
        self.facts = facts
        self.radar_topic = radar_topic
        self.latency_ns = round(latency_s * _NS)
        self.from_bag: dict[str, int] = {}

    def __call__(self, topic: str, bag_ns: int, msg: Any) -> int:
        t = stamp_ns(msg)
        if t > 0:
            return t
        self.from_bag[topic] = self.from_bag.get(topic, 0) + 1
        if topic == self.radar_topic and self.facts.triggers_bag:
            i = bisect.bisect_right(self.facts.triggers_bag, bag_ns - self.latency_ns) - 1
            return self.facts.triggers_stamp[i] if i >= 0 else 0
        return bag_ns + self.facts.offset_ns


def convert(
    source: RosSource, log: ImportedLog, stamper: Stamper, progress: Progress | None
) -> None:
    """The second pass: every chosen message into ``log``."""
    t, options = source.topics, source.options
    topics = [x for x in (t.imu, t.image, t.radar) if x]
    total = source.count(topics)
    fields = RadarFields(t.radar or "", options.doppler_field, options.rcs_field)
    for done, (topic, msgtype, bag_ns, msg) in enumerate(source.messages(topics), 1):
        t_ns = stamper(topic, bag_ns, msg)
        if topic == t.imu:
            log.write_imu(imu_of(msg, t_ns))
        elif topic == t.image:
            data, fmt = image_of(msg, msgtype, topic, options)
            log.write_image(t_ns, data, fmt)
        else:
            log.write_radar(t_ns, fields.points(msg, cdr_typestore(), options.doppler_sign))
        if progress is not None and (done % 500 == 0 or done == total):
            progress(done, total)
    for topic, n in sorted(stamper.from_bag.items()):
        how = (
            "the latest radar trigger"
            if topic == t.radar and stamper.facts.triggers_bag
            else (
                f"bag time + {stamper.facts.offset_ns / 1e9:.6f} s (the IMU's header - bag offset)"
            )
        )
        source.notes.append(f"{topic}: {n} messages had no header stamp; stamped with {how}")
    if t.radar is not None and fields.doppler is not None:
        strength = fields.strength or "none (rcs written as 0)"
        source.notes.append(
            f"{t.radar}: Doppler from field {fields.doppler!r}, rcs from {strength}"
        )


def _extrinsic(
    facts: FirstPass, given: np.ndarray | None, body: str, frame: str, what: str, notes: list[str]
) -> np.ndarray | None:
    if given is not None:
        return given
    T = resolve(list(facts.transforms.values()), body, frame) if body and frame else None
    if T is None:
        notes.append(
            f"no transform body ({body or 'IMU frame id empty'}) -> {what} "
            f"({frame or 'frame id empty'}) in the bag's TF: give it in --calibration "
            f"(T_body_{what}) or name the frames with --frame"
        )
    return T


def import_ros(
    path: Path,
    out: Path,
    options: ImportOptions,
    calibration: SourceCalibration,
    window: TimeWindow,
    metadata: dict[str, str],
    progress: Progress | None,
) -> tuple[ImportedLog, RosSource]:
    """Convert a bag into a log at ``out``; the log is closed, its source too."""
    source = RosSource(path, options, calibration)
    try:
        facts = source.first_pass()
        source.notes.extend(facts.notes)
        frames = options.frames
        body = frames.get("imu") or facts.imu_frame
        t = source.topics
        T_camera = T_radar = None
        if t.image is not None:
            T_camera = _extrinsic(
                facts,
                calibration.T_body_camera,
                body,
                frames.get("camera") or facts.camera_frame,
                "camera",
                source.notes,
            )
        if t.radar is not None:
            T_radar = _extrinsic(
                facts,
                calibration.T_body_radar,
                body,
                frames.get("radar") or facts.radar_frame,
                "radar",
                source.notes,
            )
        camera = calibration.camera or facts.camera
        if t.image is not None and camera is None:
            source.notes.append(
                "images without intrinsics: no CameraInfo topic and none in --calibration"
            )
        log = ImportedLog(out, window, metadata, T_camera, T_radar, camera if t.image else None)
        try:
            convert(source, log, Stamper(facts, t.radar, options.radar_min_latency_s), progress)
        finally:
            log.close()
        return log, source
    finally:
        source.close()
