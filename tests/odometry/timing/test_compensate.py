"""Both offsets from a simulated log, and the log moved onto the radar's clock."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from odometry.settings import OdometrySettings
from odometry.timing import (
    OffsetEstimate,
    TimeOffsets,
    TimeOffsetSettings,
    apply_time_offsets,
    compensate_time_offsets,
    estimate_time_offsets,
)
from shared.labels import read_shard
from shared.logs import DriveLog, read_log
from sim import make_config, simulate_drive
from supervision.drive import label_segment
from visc.cli import main


@pytest.fixture(scope="module")
def offset_log(tmp_path_factory: pytest.TempPathFactory) -> DriveLog:
    """A 4 s urban drive whose images are 20 ms and radar scans 30 ms late."""
    config = make_config(
        scenario="urban-car",
        seconds=4.0,
        seed=7,
        depth={"enabled": False},
        timing={"camera_time_offset_ns": 20_000_000, "radar_time_offset_ns": 30_000_000},
    )
    return read_log(simulate_drive(config, tmp_path_factory.mktemp("sim")).mcap)


def _known(camera_ns: int, radar_ns: int) -> TimeOffsets:
    return TimeOffsets(
        OffsetEstimate(camera_ns, 1e5, True, 100, 1.0),
        OffsetEstimate(radar_ns, 1e5, True, 100, 1.0),
    )


def test_applied_offsets_put_every_sensor_on_the_radar_clock(offset_log: DriveLog) -> None:
    moved = apply_time_offsets(offset_log, _known(20_000_000, 30_000_000))
    assert [f.t_ns for f in moved.radar] == [f.t_ns for f in offset_log.radar]
    assert np.array_equal(moved.imu.t_ns, offset_log.imu.t_ns + 30_000_000)
    assert np.array_equal(moved.imu.gyro, offset_log.imu.gyro)
    before = np.array([f.t_ns for f in offset_log.images])
    assert np.array_equal([f.t_ns for f in moved.images], before + 10_000_000)
    assert offset_log.imu.t_ns[0] == moved.imu.t_ns[0] - 30_000_000  # the input is untouched


def test_offsets_not_observable_leave_the_log_as_it_is(offset_log: DriveLog) -> None:
    unknown = OffsetEstimate(25_000_000, float("inf"), False, 3, 0.0, "too little rotation")
    offsets = TimeOffsets(unknown, unknown)
    assert apply_time_offsets(offset_log, offsets) is offset_log
    assert offsets.to_json()["applied_camera_ms"] == 0.0
    assert offsets.to_json()["camera_imu"]["std_ms"] is None


def test_a_log_read_without_images_gets_them_moved_too(offset_log: DriveLog) -> None:
    lean = read_log(offset_log.path, load_images=False)
    moved = apply_time_offsets(lean, _known(20_000_000, 0))
    assert [f.t_ns for f in moved.images] == [f.t_ns - 20_000_000 for f in offset_log.images]


def test_compensation_is_off_by_default_and_reports_what_it_found(offset_log: DriveLog) -> None:
    assert compensate_time_offsets(offset_log, OdometrySettings()) == (offset_log, None)
    settings = OdometrySettings(time_offsets=TimeOffsetSettings(enabled=True))
    log, offsets = compensate_time_offsets(offset_log, settings)
    assert offsets is not None
    # 4 s from a standstill, driving straight: the data cannot tell either offset, and say why
    for estimate in (offsets.camera, offsets.radar):
        assert estimate.observable or estimate.reason
        if estimate.observable:
            assert abs(estimate.offset_ns - (20e6 if estimate is offsets.camera else 30e6)) < 2e6
    assert log.radar == offset_log.radar
    # the radar's reference is the IMU, not the VIO's camera-clocked velocity: it is estimated
    # whether or not the camera's offset is known
    assert offsets.radar.samples > 0, offsets.radar.reason
    record = offsets.to_json()
    assert set(record) >= {"camera_imu", "radar_imu", "radar_camera_ms", "schema_version"}


def test_each_sensor_is_judged_by_its_own_standard_error_limit(offset_log: DriveLog) -> None:
    strict = TimeOffsetSettings(enabled=True, max_std_ms=1e-3, radar_max_std_ms=1e3)
    offsets = estimate_time_offsets(offset_log, OdometrySettings(time_offsets=strict))
    assert not offsets.camera.observable
    assert offsets.camera.reason
    # the 4 s drive's radar estimate has a standard error far above the camera's 1 µs limit,
    # yet within its own: it is applied
    assert offsets.radar.observable, offsets.radar.reason
    assert offsets.radar.std_ns > strict.max_std_ms * 1e6
    assert TimeOffsetSettings().radar_max_std_ms > TimeOffsetSettings().max_std_ms


def test_visc_label_compensates_when_enabled_and_says_what_it_applied(
    offset_log: DriveLog, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    out = tmp_path / "labels.npz"
    monkeypatch.setenv("VISC_LABELER__ODOMETRY__TIME_OFFSETS__ENABLED", "true")
    assert main(["label", str(offset_log.path), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    record = summary["time_offsets"]
    assert record["schema_version"] == 1
    assert record["radar_camera_ms"] == record["applied_radar_ms"] - record["applied_camera_ms"]
    radar_stamps = {f.t_ns for f in offset_log.radar}
    assert set(read_shard(out).arrays["pair_t1_ns"].tolist()) <= radar_stamps


def test_label_segment_compensates_when_enabled(offset_log: DriveLog) -> None:
    settings = OdometrySettings(time_offsets=TimeOffsetSettings(enabled=True))
    labels = label_segment(offset_log.path, settings=settings)
    radar_stamps = {f.t_ns for f in offset_log.radar}
    assert len(labels.shard) > 0
    assert set(labels.shard.arrays["pair_t1_ns"].tolist()) <= radar_stamps
