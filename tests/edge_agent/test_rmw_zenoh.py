"""rmw_zenoh's wire format: key expressions, the attachment map, type names and hashes."""

from __future__ import annotations

import pytest

from edge_agent.rmw_zenoh import (
    FormatError,
    TopicKey,
    check_type,
    dds_type_name,
    encode_attachment_map,
    parse_attachment,
    parse_attachment_map,
    parse_key,
    subscription_key,
    topic_key,
    type_hashes,
)
from tests.edge_agent.ros2_messages import attachment

#: std_msgs/msg/String's hash as ROS 2 Jazzy prints it (`ros2 topic info -v`).
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_a_publication_key_is_domain_topic_dds_type_and_hash() -> None:
    key = topic_key(7, "/vehicle/cam/image", "sensor_msgs/msg/Image", "RIHS01_ab")
    assert key == "7/vehicle/cam/image/sensor_msgs::msg::dds_::Image_/RIHS01_ab"
    parsed = parse_key(key)
    assert (parsed.domain_id, parsed.topic) == (7, "/vehicle/cam/image")
    assert (parsed.type_name, parsed.type_hash) == ("sensor_msgs::msg::dds_::Image_", "RIHS01_ab")
    assert subscription_key(0, "/imu/") == "0/imu/*/*"


@pytest.mark.parametrize("key", ["imu", "x/imu/T/H", "0/T/H", "0//T/H", "0/" + "a" * 2000])
def test_other_keys_are_format_errors(key: str) -> None:
    with pytest.raises(FormatError):
        parse_key(key)


def test_type_hashes_are_the_ros_distributions_rihs01() -> None:
    assert STRING_HASH in type_hashes("std_msgs/msg/String")
    assert dds_type_name("tf2_msgs/msg/TFMessage") == "tf2_msgs::msg::dds_::TFMessage_"
    imu = "sensor_msgs/msg/Imu"

    def key(ros_type: str, digest: str) -> TopicKey:
        return parse_key(topic_key(0, "/imu", ros_type, digest))

    check_type(key(imu, next(iter(type_hashes(imu)))), imu)
    with pytest.raises(FormatError, match="type hash"):
        check_type(key(imu, STRING_HASH), imu)
    with pytest.raises(FormatError, match="expected sensor_msgs/msg/Imu"):
        check_type(key("std_msgs/msg/String", STRING_HASH), imu)


def test_the_attachment_map_round_trips_with_long_values() -> None:
    entries = {b"k": b"v" * 200, b"": b"", b"source_gid": bytes(16)}
    data = encode_attachment_map(entries)
    assert data[:3] == b"\x01k\xc8"  # LEB128: 200 = 0xc8 0x01
    assert parse_attachment_map(data) == entries


def test_rmw_zenohs_attachment_gives_sequence_timestamp_and_gid() -> None:
    parsed = parse_attachment(attachment(42, 1_766_000_000_123_456_789))
    assert parsed.sequence_number == 42
    assert parsed.source_timestamp_ns == 1_766_000_000_123_456_789
    assert parsed.source_gid == bytes(range(16))


@pytest.mark.parametrize(
    "data",
    [
        b"\x05abc",  # a length past the end
        b"\xff\xff\xff\xff\xff\xff",  # a length that never ends
        encode_attachment_map({b"source_timestamp": b"12x"}),
        encode_attachment_map({b"sequence_number": b"1" * 25}),
        encode_attachment_map({b"source_gid": bytes(8)}),
        b"\x01a\x01b" * 100,  # over the bound
    ],
)
def test_malformed_attachments_are_format_errors(data: bytes) -> None:
    with pytest.raises(FormatError):
        parse_attachment(data)
