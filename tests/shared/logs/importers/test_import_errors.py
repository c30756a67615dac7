"""Every refusal of the importers names what it found: missing IMU, two candidates, unknown
encodings, no Doppler field, bounds, bad mappings and calibration files. No file is left."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.logs.importers import (
    ImportLimits,
    ImportNotFoundError,
    ImportOptions,
    ImportSourceError,
    import_log,
    parse_pairs,
    read_calibration,
)
from tests.shared.logs.importers.sources import BagSpec, write_bag1, write_bag2


def _refused(src: Path, tmp_path: Path, options: ImportOptions | None = None) -> str:
    out = tmp_path / "out.mcap"
    with pytest.raises(ImportSourceError) as info:
        import_log(src, out, options)
    assert not out.exists()
    assert not list(tmp_path.glob("out.mcap*"))
    return str(info.value)


def test_a_bag_without_imu_is_refused_with_the_topics_found(tmp_path: Path) -> None:
    message = _refused(write_bag1(tmp_path / "s.bag", BagSpec(imu_topics=())), tmp_path)
    assert "no IMU topic" in message
    assert "/ti/points (sensor_msgs/msg/PointCloud2)" in message


def test_two_imu_topics_are_refused_until_one_is_mapped(tmp_path: Path) -> None:
    src = write_bag1(tmp_path / "s.bag", BagSpec(imu_topics=("/imu/a", "/imu/b")))
    message = _refused(src, tmp_path)
    assert "2 candidate imu topics (/imu/a, /imu/b)" in message
    assert "--map imu=" in message
    report = import_log(src, tmp_path / "ok.mcap", ImportOptions(topics={"imu": "/imu/a"}))
    assert report.sources["imu"] == "/imu/a"


def test_a_mapped_topic_that_is_absent_or_of_another_type_is_refused(tmp_path: Path) -> None:
    src = write_bag1(tmp_path / "s.bag", BagSpec())
    absent = _refused(src, tmp_path, ImportOptions(topics={"radar": "/nope"}))
    assert "--map radar=/nope: no such topic" in absent
    assert "/imu/data" in absent
    wrong = _refused(src, tmp_path, ImportOptions(topics={"radar": "/imu/data"}))
    assert "type sensor_msgs/msg/Imu is not sensor_msgs/msg/PointCloud2" in wrong


def test_an_unknown_image_encoding_is_refused_naming_the_known_ones(tmp_path: Path) -> None:
    src = write_bag2(tmp_path / "s", BagSpec(image="raw", image_encoding="yuv422"))
    message = _refused(src, tmp_path)
    assert "unknown image encoding 'yuv422'" in message
    assert "mono8" in message


def test_a_cloud_without_doppler_is_refused_listing_its_fields(tmp_path: Path) -> None:
    spec = BagSpec(radar_fields=("x", "y", "z", "intensity"))
    message = _refused(write_bag1(tmp_path / "s.bag", spec), tmp_path)
    assert "no Doppler field" in message
    assert "fields: x, y, z, intensity" in message
    assert "--doppler-field" in message


def test_a_named_doppler_field_must_exist(tmp_path: Path) -> None:
    src = write_bag1(tmp_path / "s.bag", BagSpec())
    message = _refused(src, tmp_path, ImportOptions(doppler_field="v_doppler_mps"))
    assert "no field 'v_doppler_mps'" in message


def test_a_message_over_the_bound_is_refused_before_it_is_decoded(tmp_path: Path) -> None:
    src = write_bag1(tmp_path / "s.bag", BagSpec())
    options = ImportOptions(limits=ImportLimits(message_bytes=300))
    message = _refused(src, tmp_path, options)
    assert "over the 300-byte bound" in message


def test_an_image_over_the_pixel_bound_is_refused(tmp_path: Path) -> None:
    src = write_bag2(tmp_path / "s", BagSpec(image="raw"))
    message = _refused(src, tmp_path, ImportOptions(limits=ImportLimits(image_pixels=10)))
    assert "8 x 6 pixels" in message


def test_sources_that_are_not_bags_or_euroc_folders(tmp_path: Path) -> None:
    (tmp_path / "folder").mkdir()
    (tmp_path / "folder" / "notes.txt").write_text("hi")
    assert "notes.txt" in _refused(tmp_path / "folder", tmp_path)
    (tmp_path / "x.bag").write_bytes(b"not a bag")
    assert "not a readable ROS bag" in _refused(tmp_path / "x.bag", tmp_path)
    with pytest.raises(ImportNotFoundError):
        import_log(tmp_path / "missing.bag", tmp_path / "o.mcap")


def test_calibration_files_are_bounded_and_checked(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("a: 1\n" * 100)
    with pytest.raises(ImportSourceError, match="over the 50 bound"):
        read_calibration(big, 50)
    empty = tmp_path / "empty.yaml"
    empty.write_text("unrelated: 3\n")
    with pytest.raises(ImportSourceError, match=r"no calibration found \(keys: unrelated"):
        read_calibration(empty, 1000)
    skew = tmp_path / "skew.yaml"
    skew.write_text("T_body_radar: [1, 1, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n")
    with pytest.raises(ImportSourceError, match="not a rigid transform"):
        read_calibration(skew, 1000)


def test_options_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ImportSourceError, match="unknown role"):
        ImportOptions(topics={"lidar": "/x"})
    with pytest.raises(ImportSourceError, match="not ROLE=VALUE"):
        parse_pairs(["imu"], "--map")
    with pytest.raises(ImportSourceError, match="duration"):
        ImportOptions(duration_s=0)
    src = write_bag1(tmp_path / "s.bag", BagSpec())
    assert "trigger topic /t is not in the bag" in _refused(
        src, tmp_path, ImportOptions(radar_trigger="/t")
    )
