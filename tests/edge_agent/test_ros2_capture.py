"""The live ROS 2 sources built from the edge settings, and the settings' checks."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from pydantic import ValidationError

from edge_agent.errors import EdgeConfigError
from edge_agent.ros2_capture import ros2_zenoh_source, rosbag2_source
from edge_agent.settings import EdgeAgentSettings, EdgeSettings
from tests.edge_agent.ros2_messages import MAPPING


def settings(tmp_path: Path, **edge: object) -> EdgeAgentSettings:
    return EdgeAgentSettings(data_dir=tmp_path, edge=EdgeSettings(**edge))


def test_rosbag2_needs_an_existing_folder(tmp_path: Path) -> None:
    with pytest.raises(EdgeConfigError, match="not a folder"):
        rosbag2_source(settings(tmp_path), tmp_path / "missing", threading.Event())


def test_rosbag2_maps_by_ros2_topics_and_keeps_its_state_in_the_spool(tmp_path: Path) -> None:
    s = settings(tmp_path, ros2_topics=MAPPING, rosbag2_settle_s=3.0)
    source = rosbag2_source(s, tmp_path, threading.Event())
    assert dict(source.options.topics) == MAPPING
    assert source.options.format == "rosbag2"
    assert source.state_path.parent == s.spool_dir
    assert source.settle_s == 3.0


def test_ros2_zenoh_subscribes_by_role_with_the_contract_names_as_defaults(
    tmp_path: Path,
) -> None:
    source = ros2_zenoh_source(
        settings(tmp_path, ros2_topics={"imu": "/imu/data"}), threading.Event()
    )
    topics = {s.role: (s.topic, s.ros_type) for s in source.subs.values()}
    assert topics["imu"] == ("/imu/data", "sensor_msgs/msg/Imu")
    assert topics["radar"] == ("/radar/points", "sensor_msgs/msg/PointCloud2")
    assert topics["tf_static"] == ("/tf_static", "tf2_msgs/msg/TFMessage")
    assert "gnss" not in topics


def test_one_topic_for_two_roles_is_a_config_error(tmp_path: Path) -> None:
    s = settings(tmp_path, ros2_topics={"imu": "/radar/points"})
    with pytest.raises(EdgeConfigError, match="two roles"):
        ros2_zenoh_source(s, threading.Event())


@pytest.mark.parametrize("topics", [{"lidar": "/x"}, {"imu": "imu"}, {"imu": "/a b"}])
def test_bad_ros2_topics_are_refused_by_the_settings(topics: dict[str, str]) -> None:
    with pytest.raises(ValidationError, match="ros2_topics"):
        EdgeSettings(ros2_topics=topics)
