"""The wire format of ROS 2 topics over Zenoh (rmw_zenoh_cpp), read without ROS.

Checked against ros2/rmw_zenoh at commit bfc065f8c80cc3bc4d1963dc44ac5a472460903a (2024-10-16):
``liveliness_utils.cpp`` (``TopicInfo``), ``zenoh_utils.cpp`` (``create_map_and_set_sequence_num``)
and ``rmw_publisher_data.cpp`` (``PublisherData::publish``).

* **Key expression** of a publication: ``<domain_id>/<topic>/<type_name>/<type_hash>``
  (``TopicInfo``): the topic's fully qualified name without its leading (and trailing) ``/``,
  the DDS-style type name rmw_zenoh's type support gives (``sensor_msgs::msg::dds_::Imu_``; that
  source is not among the snapshot's ``src/detail/`` files) and the ``RIHS01_<64 hex>`` hash.
* **Payload**: the message in CDR with its 4-byte encapsulation header (as in a rosbag2 MCAP).
* **Attachment**: a Zenoh bytes map of ``sequence_number`` and ``source_timestamp`` (decimal
  ASCII; the timestamp in ns since the epoch) and ``source_gid`` (16 bytes). The map is a run of
  entries, each key then value as a LEB128 length followed by that many bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from edge_agent.errors import SourceError

#: A key expression longer than this is not one of ours (a topic name is at most a few hundred).
MAX_KEY_CHARS = 1024
#: The attachment is three short entries; anything larger is refused before it is parsed.
MAX_ATTACHMENT_BYTES = 256
GID_BYTES = 16
_HASH_PREFIX = "RIHS01_"
#: The ROS distributions whose message definitions give the accepted type hashes.
_STORES = ("ROS2_IRON", "ROS2_JAZZY", "ROS2_KILTED")


class FormatError(SourceError):
    """Bytes or a key that are not rmw_zenoh's format (the sample is dropped)."""


@dataclass(frozen=True)
class TopicKey:
    """The parts of a publication's key expression."""

    domain_id: int
    topic: str  # with its leading "/"
    type_name: str  # the DDS-style name, as in the key
    type_hash: str


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to each publication (None for an entry that is absent)."""

    sequence_number: int | None
    source_timestamp_ns: int | None
    source_gid: bytes | None


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/Imu`` -> ``sensor_msgs::msg::dds_::Imu_`` (rmw_zenoh's type name)."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def topic_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The key expression a publisher of ``topic`` puts its samples on."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def subscription_key(domain_id: int, topic: str) -> str:
    """The key expression matching every type published on ``topic`` (checked per sample)."""
    return f"{domain_id}/{topic.strip('/')}/*/*"


def parse_key(key: str) -> TopicKey:
    """The parts of a publication key; FormatError for anything else."""
    if len(key) > MAX_KEY_CHARS:
        raise FormatError(f"key expression of {len(key)} characters")
    parts = key.split("/")
    if len(parts) < 4 or not parts[0].isdigit() or not all(parts[1:-2]):
        raise FormatError(f"key {key[:100]!r} is not <domain>/<topic>/<type>/<hash>")
    return TopicKey(int(parts[0]), "/" + "/".join(parts[1:-2]), parts[-2], parts[-1])


@lru_cache(maxsize=64)
def type_hashes(ros_type: str) -> frozenset[str]:
    """The RIHS01 hashes of ``ros_type`` in the distributions that publish hashes."""
    from rosbags.typesys import Stores, get_typestore

    hashes = set()
    for store in _STORES:
        typestore = get_typestore(Stores[store])
        if ros_type in typestore.types:
            hashes.add(typestore.hash_rihs01(ros_type))
    return frozenset(hashes)


def _leb128(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 28:
            raise FormatError("attachment: a length runs past the end")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


def parse_attachment_map(data: bytes) -> dict[bytes, bytes]:
    """The entries of a Zenoh bytes map; FormatError for other bytes."""
    if len(data) > MAX_ATTACHMENT_BYTES:
        raise FormatError(f"attachment of {len(data)} bytes")
    out: dict[bytes, bytes] = {}
    pos = 0
    while pos < len(data):
        item = []
        for _ in range(2):
            size, pos = _leb128(data, pos)
            if pos + size > len(data):
                raise FormatError("attachment: an entry runs past the end")
            item.append(bytes(data[pos : pos + size]))
            pos += size
        out[item[0]] = item[1]
    return out


def encode_attachment_map(entries: dict[bytes, bytes]) -> bytes:
    """The bytes of a Zenoh bytes map (what rmw_zenoh attaches), for tests and tools."""
    out = bytearray()
    for item in (b for pair in entries.items() for b in pair):
        size = len(item)
        while True:
            out.append((size & 0x7F) | (0x80 if size > 0x7F else 0))
            size >>= 7
            if not size:
                break
        out += item
    return bytes(out)


def _decimal(value: bytes | None, name: str) -> int | None:
    if value is None:
        return None
    if not 1 <= len(value) <= 19 or not value.isdigit():
        raise FormatError(f"attachment: {name} {value[:20]!r} is not a decimal number")
    return int(value)


def parse_attachment(data: bytes) -> Attachment:
    """rmw_zenoh's attachment; FormatError when it is not a map or an entry is malformed."""
    entries = parse_attachment_map(data)
    gid = entries.get(b"source_gid")
    if gid is not None and len(gid) != GID_BYTES:
        raise FormatError(f"attachment: source_gid of {len(gid)} bytes, not {GID_BYTES}")
    return Attachment(
        _decimal(entries.get(b"sequence_number"), "sequence_number"),
        _decimal(entries.get(b"source_timestamp"), "source_timestamp"),
        gid,
    )


def check_type(key: TopicKey, ros_type: str) -> None:
    """FormatError unless ``key`` names ``ros_type`` with one of its known hashes."""
    if key.type_name != dds_type_name(ros_type):
        raise FormatError(f"{key.topic}: type {key.type_name[:100]!r}, expected {ros_type}")
    if not key.type_hash.startswith(_HASH_PREFIX) or key.type_hash not in type_hashes(ros_type):
        raise FormatError(f"{key.topic}: type hash {key.type_hash[:80]!r} is not {ros_type}'s")
