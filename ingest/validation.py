"""Checks an assembled log must pass to be labelled; a log that fails goes to quarantine.

:func:`validate_log` returns the reasons a log fails, each a string with a stable code before
the first ``:`` (metrics count rejections by that code):

======================  ======================================================================
code                    meaning
======================  ======================================================================
``too_large``           the log is over the size limit (``too_large:SIZE>LIMIT``)
``not_mcap``            not an MCAP file at all (bad magic, empty)
``decompression_bomb``  a chunk claims or inflates past the decompression bounds (the settings
                        ``max_chunk_decompressed_bytes`` and the like), refused unread
``truncated``           no footer or summary: the recording was cut (``truncated:WHY``)
``missing_topic``       a required topic has no message (``missing_topic:/imu``)
``wrong_type``          a required topic carries another type (``wrong_type:/imu:TYPE``)
``rate_low``            mean rate under its minimum (``rate_low:/radar/points:3.2Hz<8Hz``)
``too_short``           the recording spans less than the minimum duration
``non_monotonic``       log times of a topic go backwards or repeat, in file order (``:/imu:N``)
``non_finite``          NaN/inf values: IMU samples or radar points (``non_finite:/radar/points:N``)
``undecodable``         messages of a topic that do not decode (``undecodable:/imu:N``)
``no_calibration``      extrinsics or intrinsics missing (``no_calibration:WHAT``)
======================  ======================================================================

The log is read once, a message at a time (bounded memory), in file order; the public readers of
:mod:`shared.logs` sort by log time, which would hide out-of-order stamps, so this reads through
the container directly.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from ingest.settings import ValidationSettings
from shared.logs import (
    Calibration,
    CameraInfo,
    DecompressionLimitError,
    DecompressionLimits,
    ImuSample,
    LogError,
    RadarFrame,
    StaticTransform,
    TopicNames,
)
from shared.logs.cdr import CdrError
from shared.logs.container import McapFile
from shared.logs.reader import DECODERS
from shared.logs.schemas import MESSAGE_ENCODING, ROLE_TYPES, canonical_name

REQUIRED_ROLES: Final = ("imu", "image", "camera_info", "radar", "tf_static")
_RATE_ROLES: Final = ("imu", "image", "radar")
_DECODED_ROLES: Final = ("imu", "camera_info", "radar", "tf_static")


def reason_code(reason: str) -> str:
    """The stable code of a reason (the part before the first ``:``)."""
    return reason.split(":", 1)[0]


@dataclass
class _Topic:
    role: str | None
    schema: str
    count: int = 0
    first_ns: int = 0
    last_ns: int = -1
    backwards: int = 0
    non_finite: int = 0
    undecodable: int = 0

    def rate_hz(self) -> float:
        span = self.last_ns - self.first_ns
        return (self.count - 1) * 1e9 / span if self.count > 1 and span > 0 else 0.0


@dataclass
class LogFacts:
    """What one pass over a log found; :func:`validate_log` turns it into reasons."""

    size: int
    truncated: bool = False
    truncated_why: str = ""
    start_ns: int = 0
    end_ns: int = 0
    topics: dict[str, _Topic] = field(default_factory=dict)
    transforms: dict[tuple[str, str], StaticTransform] = field(default_factory=dict)
    camera_info: CameraInfo | None = None
    radar_frame: str | None = None
    imu_frame: str | None = None

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def summary(self) -> dict[str, Any]:
        """A JSON-able summary for the catalog: per-topic counts and rates."""
        return {
            "topics": {
                name: {"count": t.count, "rate_hz": round(t.rate_hz(), 3), "type": t.schema}
                for name, t in sorted(self.topics.items())
            },
            "messages": self.message_count,
            "duration_s": round(self.duration_s, 6),
        }


def scan_log(path: Path, topics: TopicNames, limits: DecompressionLimits | None = None) -> LogFacts:
    """Read the log once, checking each message; LogError when it is not an MCAP at all,
    DecompressionLimitError when it would decompress past ``limits``."""
    roles = {name: role for role, name in topics.by_role().items()}
    facts = LogFacts(size=path.stat().st_size)
    first = True
    with McapFile(path, limits or DecompressionLimits()) as f:
        messages = f.messages()
        while True:
            try:
                m = next(messages)
            except StopIteration:
                break
            except DecompressionLimitError:
                raise
            except LogError as err:  # an index that points nowhere, a chunk cut short
                facts.truncated, facts.truncated_why = True, str(err).split(": ", 1)[-1]
                break
            channel = m.channel
            topic = facts.topics.get(channel.topic)
            if topic is None:
                role = roles.get(channel.topic)
                schema = canonical_name(channel.schema_name)
                if role is not None and (
                    channel.message_encoding != MESSAGE_ENCODING or schema != ROLE_TYPES[role]
                ):
                    role = None  # named like a sensor topic but of another type
                topic = facts.topics[channel.topic] = _Topic(role, schema, first_ns=m.log_time)
            _check_message(facts, topic, m.log_time, m.data)
            if first:
                facts.start_ns, facts.end_ns, first = m.log_time, m.log_time, False
            facts.start_ns = min(facts.start_ns, m.log_time)
            facts.end_ns = max(facts.end_ns, m.log_time)
        if not facts.truncated and not f.indexed:
            facts.truncated = f.report.truncated or not f.has_footer
            facts.truncated_why = f.report.reason or "no footer (the recording was cut)"
    return facts


def _check_message(facts: LogFacts, topic: _Topic, log_time: int, data: memoryview) -> None:
    if topic.count and log_time <= topic.last_ns:
        topic.backwards += 1
    topic.count += 1
    topic.last_ns = max(topic.last_ns, log_time)
    if topic.role not in _DECODED_ROLES:
        return
    decoder: Callable[[Any], Any] = DECODERS[ROLE_TYPES[topic.role]]
    try:
        record = decoder(data)
    except (CdrError, LogError, ValueError, struct.error):
        topic.undecodable += 1
        return
    if isinstance(record, ImuSample):
        facts.imu_frame = facts.imu_frame or record.frame_id
        if not (np.isfinite(record.accel).all() and np.isfinite(record.gyro).all()):
            topic.non_finite += 1
    elif isinstance(record, RadarFrame):
        facts.radar_frame = facts.radar_frame or record.frame_id
        topic.non_finite += int((~record.finite_mask()).sum())
    elif isinstance(record, CameraInfo):
        facts.camera_info = facts.camera_info or record
    elif isinstance(record, tuple):
        facts.transforms.update({(tf.parent, tf.child): tf for tf in record})


def validate_log(
    path: Path, topics: TopicNames, limits: ValidationSettings, max_bytes: int
) -> tuple[list[str], LogFacts | None]:
    """The reasons ``path`` fails validation (empty = good), and what the scan found."""
    size = path.stat().st_size
    if size > max_bytes:
        return [f"too_large:{size}>{max_bytes}"], None
    bounds = DecompressionLimits(
        limits.max_chunk_decompressed_bytes,
        limits.max_log_decompressed_bytes,
        limits.max_decompression_ratio,
    )
    try:
        facts = scan_log(path, topics, bounds)
    except DecompressionLimitError as err:
        return [f"decompression_bomb:{str(err).split(': ', 1)[-1]}"], None
    except LogError as err:
        return [f"not_mcap:{str(err).split(': ', 1)[-1]}"], None
    reasons: list[str] = []
    if facts.truncated:
        reasons.append(f"truncated:{facts.truncated_why}")
    by_name = topics.by_role()
    minimum = {
        "imu": limits.min_imu_hz,
        "image": limits.min_image_hz,
        "radar": limits.min_radar_hz,
    }
    for role in REQUIRED_ROLES:
        name = by_name[role]
        topic = facts.topics.get(name)
        if topic is None or topic.count == 0:
            reasons.append(f"missing_topic:{name}")
            continue
        if topic.role is None:
            reasons.append(f"wrong_type:{name}:{topic.schema}")
            continue
        if role in _RATE_ROLES and topic.rate_hz() < minimum[role]:
            reasons.append(f"rate_low:{name}:{topic.rate_hz():.1f}Hz<{minimum[role]:g}Hz")
    for name, topic in sorted(facts.topics.items()):
        if topic.role is None:
            continue
        if topic.backwards:
            reasons.append(f"non_monotonic:{name}:{topic.backwards}")
        if topic.non_finite:
            reasons.append(f"non_finite:{name}:{topic.non_finite}")
        if topic.undecodable:
            reasons.append(f"undecodable:{name}:{topic.undecodable}")
    if facts.message_count and facts.duration_s < limits.min_duration_s:
        reasons.append(f"too_short:{facts.duration_s:.2f}s<{limits.min_duration_s:g}s")
    reasons.extend(_calibration(facts, topics))
    return reasons, facts


def _calibration(facts: LogFacts, topics: TopicNames) -> list[str]:
    if not facts.topics.get(topics.tf_static) and not facts.topics.get(topics.camera_info):
        return ["no_calibration:no tf_static and no camera_info"]
    try:
        Calibration.from_parts(
            list(facts.transforms.values()),
            facts.camera_info,
            source="log",
            radar_frame=facts.radar_frame or "radar",
            imu_frame=facts.imu_frame or "base_link",
            camera_info_topic=topics.camera_info,
            tf_topic=topics.tf_static,
        )
    except LogError as err:
        return [f"no_calibration:{str(err).removeprefix('log: calibration incomplete: ')}"]
    return []
