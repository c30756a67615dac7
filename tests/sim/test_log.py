"""Simulated logs are valid ROS 2 MCAP with the expected topics, rates and fields."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from shared.ids import validate_id
from shared.logs import read_log
from shared.truth import load_truth
from sim import DriveResult

TOPICS = {
    "/imu": "sensor_msgs/msg/Imu",
    "/camera/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/radar/points": "sensor_msgs/msg/PointCloud2",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}


def _stamps(reader: AnyReader, topic: str) -> np.ndarray:
    conns = [c for c in reader.connections if c.topic == topic]
    return np.array([t for _, t, _ in reader.messages(connections=conns)], dtype=np.int64)


def test_log_is_ros2_mcap_that_rosbags_reads_with_expected_topics_and_rates(
    urban_drive: DriveResult,
) -> None:
    with AnyReader([urban_drive.mcap]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/imu"] == 500
        assert counts["/camera/image/compressed"] == counts["/camera/camera_info"] == 100
        assert counts["/radar/points"] == 50
        assert counts["/tf_static"] == 1
        for topic, period in (
            ("/imu", 0.01),
            ("/camera/image/compressed", 0.05),
            ("/radar/points", 0.1),
        ):
            stamps = _stamps(reader, topic)
            assert (np.diff(stamps) > 0).all()
            assert np.median(np.diff(stamps)) * 1e-9 == pytest.approx(period, rel=0.02)
        radar = [c for c in reader.connections if c.topic == "/radar/points"]
        _, t, raw = next(iter(reader.messages(connections=radar)))
        cloud: Any = reader.deserialize(raw, radar[0].msgtype)
        assert [f.name for f in cloud.fields] == ["x", "y", "z", "v_r", "rcs"]
        assert {f.datatype for f in cloud.fields} == {7}  # FLOAT32
        assert cloud.point_step == 20
        assert cloud.header.frame_id == "radar"
        assert cloud.header.stamp.sec * 10**9 + cloud.header.stamp.nanosec == t
        info_conn = [c for c in reader.connections if c.topic == "/camera/camera_info"]
        info: Any = reader.deserialize(
            next(iter(reader.messages(connections=info_conn)))[2], info_conn[0].msgtype
        )
        assert (info.width, info.height) == (640, 480)
        assert info.k[0] == 500.0
        assert info.k[2] == 319.5
        tf_conn = [c for c in reader.connections if c.topic == "/tf_static"]
        tf: Any = reader.deserialize(
            next(iter(reader.messages(connections=tf_conn)))[2], tf_conn[0].msgtype
        )
        assert {(x.header.frame_id, x.child_frame_id) for x in tf.transforms} == {
            ("base_link", "camera_optical"),
            ("base_link", "radar"),
        }


def test_log_reads_back_through_shared_logs(urban_drive: DriveResult) -> None:
    log = read_log(urban_drive.mcap)
    truth = load_truth(urban_drive.truth)
    assert len(log.imu) == 500
    assert len(log.images) == 100
    assert len(log.radar) == 50
    assert log.images[0].decode().shape == (480, 640, 3)
    assert log.camera_info is not None
    np.testing.assert_allclose(log.camera_info.K, truth["camera_K"])
    np.testing.assert_array_equal(log.imu.t_ns, truth["body_t_ns"])
    np.testing.assert_array_equal([im.t_ns for im in log.images], truth["camera_t_ns"])
    np.testing.assert_array_equal([f.t_ns for f in log.radar], truth["radar_t_ns"])
    for k in (0, 17, 49):
        np.testing.assert_array_equal(log.radar[k].points, truth.radar(k)["points"])
    T = {(s.parent, s.child): s.T for s in log.static_transforms}
    np.testing.assert_allclose(T[("base_link", "radar")], truth["T_body_radar"], atol=1e-12)
    np.testing.assert_allclose(
        T[("base_link", "camera_optical")], truth["T_body_camera"], atol=1e-12
    )
    still = log.imu.accel[:150]  # the car waits 2 s before pulling away
    assert np.linalg.norm(still.mean(0)) == pytest.approx(9.81, abs=0.1)


def test_ids_are_valid_and_files_sit_where_the_fleet_expects_them(urban_drive: DriveResult) -> None:
    validate_id(urban_drive.vehicle)
    validate_id(urban_drive.log)
    assert urban_drive.vehicle == "sim-car-000"
    assert urban_drive.log == "urban-car-s5-000"
    assert urban_drive.mcap.parent.name == urban_drive.vehicle
    assert urban_drive.truth.name == f"{urban_drive.log}.gt.npz"
    assert urban_drive.depth is not None
    assert urban_drive.depth.name == f"{urban_drive.log}.depth.npz"


def test_campus_drone_log_has_every_stream(campus_drive: DriveResult) -> None:
    with AnyReader([campus_drive.mcap]) as reader:
        assert {c.topic for c in reader.connections} == set(TOPICS)
    truth = load_truth(campus_drive.truth)
    assert truth["instance_kind"].tolist().count("pillar") == 10
    assert (np.diff(truth["radar_offsets"]) > 50).all()
    heights = truth["body_position"][:, 2]
    assert heights.min() > 2.0
