"""ROS 1 bags and rosbag2 folders written by rosbags, imported, read back by our reader and by
the independent ``mcap`` reader, and checked by the ingest validator."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin

from ingest.settings import ValidationSettings
from ingest.validation import validate_log
from shared.logs import TopicNames, read_log
from shared.logs.importers import ImportOptions, import_log
from tests.shared.logs.importers.sources import (
    T0,
    T_BODY_CAMERA,
    T_BODY_RADAR,
    BagSpec,
    imu_values,
    jpeg,
    radar_points,
    write_bag1,
    write_bag2,
)
from visc.cli import main


def _reasons(path: Path) -> list[str]:
    return validate_log(path, TopicNames(), ValidationSettings(), 1 << 40)[0]


def _source(tmp_path: Path, kind: str, spec: BagSpec) -> Path:
    if kind == "rosbag1":
        return write_bag1(tmp_path / "src.bag", spec)
    storage = StoragePlugin.MCAP if kind == "rosbag2-mcap" else StoragePlugin.SQLITE3
    return write_bag2(tmp_path / "src", spec, storage)


@pytest.mark.parametrize("kind", ["rosbag1", "rosbag2", "rosbag2-mcap"])
def test_a_full_bag_imports_into_a_log_the_validator_accepts(tmp_path: Path, kind: str) -> None:
    out = tmp_path / "out.mcap"
    report = import_log(_source(tmp_path, kind, BagSpec()), out)
    assert report.format == kind.split("-")[0]
    assert report.sources["imu"] == "/imu/data"
    assert report.sources["radar"] == "/ti/points"
    assert _reasons(out) == []
    log = read_log(out)
    assert len(log.imu) == 240
    assert len(log.radar) == 12
    assert len(log.images) == 12
    accel, gyro = imu_values(7)
    np.testing.assert_allclose(log.imu.accel[7], accel)
    np.testing.assert_allclose(log.imu.gyro[7], gyro)
    assert log.imu.t_ns[0] == T0  # header stamps, not bag times (1 ms later)
    assert log.imu.orientation is None  # orientation_covariance[0] = -1: none
    scan = radar_points(3)
    np.testing.assert_array_equal(log.radar[3].points[:, :3], scan[:, :3])
    np.testing.assert_array_equal(log.radar[3].v_r, scan[:, 4])  # TI's "velocity"
    np.testing.assert_array_equal(log.radar[3].rcs, scan[:, 3])  # "intensity"
    assert log.images[2].data == jpeg(2)
    cal = log.calibration
    np.testing.assert_allclose(cal.T_body_radar, T_BODY_RADAR, atol=1e-12)
    np.testing.assert_allclose(cal.T_body_camera, T_BODY_CAMERA, atol=1e-12)
    assert cal.camera.width == 32
    assert cal.camera.K[0, 0] == 30.0
    np.testing.assert_allclose(cal.camera.D, [0.1, -0.01, 0, 0, 0])


def test_the_independent_mcap_reader_sees_the_contract_topics_and_types(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    import_log(write_bag1(tmp_path / "src.bag", BagSpec()), out)
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        by_topic = {summary.channels[i].topic: n for i, n in counts.items()}
    assert types == {
        "/imu": "sensor_msgs/msg/Imu",
        "/radar/points": "sensor_msgs/msg/PointCloud2",
        "/camera/image/compressed": "sensor_msgs/msg/CompressedImage",
        "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
        "/tf_static": "tf2_msgs/msg/TFMessage",
    }
    assert by_topic["/imu"] == 240
    assert by_topic["/tf_static"] == 1


def test_raw_rgb_images_become_lossless_png_in_bgr_order(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    import_log(write_bag2(tmp_path / "src", BagSpec(image="raw")), out)
    frame = read_log(out).images[1]
    assert frame.format == "png"
    rgb = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3) + 1
    np.testing.assert_array_equal(frame.decode(), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert _reasons(out) == []


def test_a_radar_only_source_gives_a_log_that_lists_the_missing_camera(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    report = import_log(write_bag1(tmp_path / "src.bag", BagSpec(image=None)), out)
    assert "no Image/CompressedImage topic: the log has no camera" in report.notes
    assert _reasons(out) == [
        "missing_topic:/camera/image/compressed",
        "missing_topic:/camera/camera_info",
        "no_calibration:no transform base_link->camera_optical in /tf_static; "
        "no /camera/camera_info message",
    ]
    assert len(read_log(out).radar) == 12


def test_unstamped_scans_take_the_latest_trigger_stamp(tmp_path: Path) -> None:
    spec = BagSpec(radar_stamped=False, trigger=True)
    out = tmp_path / "out.mcap"
    options = ImportOptions(radar_trigger="/radar/trigger")
    import_log(write_bag1(tmp_path / "src.bag", spec), out, options)
    stamps = [f.t_ns for f in read_log(out).radar]
    assert stamps == [T0 + 52_000_000 + k * 100_000_000 for k in range(12)]


def test_a_minimum_latency_gives_each_scan_its_own_earlier_trigger(tmp_path: Path) -> None:
    spec = BagSpec(radar_stamped=False, trigger=True)
    out = tmp_path / "out.mcap"
    # scans arrive 20 ms after their trigger: a 30 ms minimum latency skips to the one before
    options = ImportOptions(radar_trigger="/radar/trigger", radar_min_latency_s=0.03)
    import_log(write_bag1(tmp_path / "src.bag", spec), out, options)
    stamps = [f.t_ns for f in read_log(out).radar]
    assert stamps == [T0 + 52_000_000 + k * 100_000_000 for k in range(11)]


def test_unstamped_scans_without_trigger_take_bag_time_in_the_imu_clock(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    report = import_log(write_bag1(tmp_path / "src.bag", BagSpec(radar_stamped=False)), out)
    # bag time is 70 ms after the frame's base; the IMU's header is 1 ms before its bag time
    stamps = [f.t_ns for f in read_log(out).radar]
    assert stamps == [T0 + 71_000_000 + k * 100_000_000 for k in range(12)]
    assert any("12 messages had no header stamp" in n for n in report.notes)


def test_mapping_flags_and_calibration_override_the_bag(tmp_path: Path) -> None:
    spec = BagSpec(imu_topics=("/imu/a", "/imu/b"), tf=False)
    cal = tmp_path / "cal.yaml"
    cal.write_text(
        "topic_imu: /imu/b\nl_b_r_x: 0.03\nl_b_r_y: 0.03\nl_b_r_z: -0.06\n"
        "q_b_r_x: 0.0\nq_b_r_y: 0.0\nq_b_r_z: 0.0\nq_b_r_w: 1.0\n"
        "T_body_camera: {translation: [0, 0, 0], quaternion: [-0.5, 0.5, -0.5, 0.5]}\n"
    )
    out = tmp_path / "out.mcap"
    report = import_log(write_bag1(tmp_path / "src.bag", spec), out, ImportOptions(calibration=cal))
    assert report.sources["imu"] == "/imu/b"
    log = read_log(out)
    np.testing.assert_allclose(log.calibration.T_body_radar[:3, 3], [0.03, 0.03, -0.06])
    np.testing.assert_allclose(log.calibration.T_body_camera[:3, :3] @ [0, 0, 1], [1, 0, 0])
    assert _reasons(out) == []


def test_an_empty_radar_frame_id_is_named_by_the_frame_flag(tmp_path: Path) -> None:
    src = write_bag1(tmp_path / "src.bag", BagSpec(radar_frame=""))
    report = import_log(src, tmp_path / "a.mcap")
    assert any("no transform body (imu_link) -> radar (frame id empty)" in n for n in report.notes)
    assert _reasons(tmp_path / "a.mcap") == [
        "no_calibration:no transform base_link->radar in /tf_static"
    ]
    import_log(src, tmp_path / "b.mcap", ImportOptions(frames={"radar": "radar_link"}))
    T = read_log(tmp_path / "b.mcap").calibration.T_body_radar
    np.testing.assert_allclose(T, T_BODY_RADAR, atol=1e-12)


def test_images_without_camera_info_take_intrinsics_from_the_calibration(tmp_path: Path) -> None:
    src = write_bag1(tmp_path / "src.bag", BagSpec(camera_info=False))
    report = import_log(src, tmp_path / "a.mcap")
    assert any("images without intrinsics" in n for n in report.notes)
    reasons = _reasons(tmp_path / "a.mcap")
    assert reasons == [
        "missing_topic:/camera/camera_info",
        "no_calibration:no /camera/camera_info message",
    ]
    cal = tmp_path / "cal.yaml"
    cal.write_text("camera: {width: 32, height: 24, intrinsics: [30, 30, 16, 12], D: []}\n")
    import_log(src, tmp_path / "b.mcap", ImportOptions(calibration=cal))
    assert _reasons(tmp_path / "b.mcap") == []
    log = read_log(tmp_path / "b.mcap")
    np.testing.assert_allclose(log.calibration.T_body_camera, T_BODY_CAMERA, atol=1e-12)


def test_the_cli_prints_the_table_and_the_validators_verdict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write_bag1(tmp_path / "src.bag", BagSpec())
    assert main(["log", "import", str(src), "--out", str(tmp_path / "o.mcap")]) == 0
    out = capsys.readouterr().out
    assert "/radar/points" in out
    assert "valid for labelling (ingest validator: no reasons)" in out


def test_window_and_doppler_sign_flags(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    options = ImportOptions(start_s=0.3, duration_s=0.5, doppler_sign=-1.0)
    import_log(write_bag1(tmp_path / "src.bag", BagSpec()), out, options)
    log = read_log(out)
    assert log.imu.t_ns.min() >= T0 + 300_000_000
    assert log.imu.t_ns.max() < T0 + 800_000_000
    assert len(log.imu) == 100
    k = (log.radar[0].t_ns - T0 - 52_000_000) // 100_000_000
    np.testing.assert_array_equal(log.radar[0].v_r, -radar_points(int(k))[:, 4])


def test_progress_reports_every_converted_message(tmp_path: Path) -> None:
    seen: list[tuple[int, int]] = []
    import_log(
        write_bag1(tmp_path / "src.bag", BagSpec()),
        tmp_path / "o.mcap",
        progress=lambda d, t: seen.append((d, t)),
    )
    assert seen[-1] == (264, 264)
