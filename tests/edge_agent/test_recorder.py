"""The recorder and the replay source: rotation, latched calibration, salvage, pause."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from edge_agent.errors import SourceError
from edge_agent.recorder import Recorder
from edge_agent.sources import ReplaySource
from edge_agent.spool import ORPHAN_AGE_NS, Spool
from shared.files import temp_name
from shared.logs import TopicNames, inspect_log, read_log
from tests.edge_agent.conftest import Clock
from tests.edge_agent.logs import START_NS, write_log


def run(recorder: Recorder) -> list[str]:
    outcomes: list[str] = []
    while (result := recorder.step()).outcome != "end":
        outcomes.append(result.outcome)
    return outcomes


def test_replay_is_recorded_into_segments_rotated_by_duration(
    spool: Spool, tmp_path: Path, clock: Clock
) -> None:
    src = write_log(tmp_path / "drive.mcap", seconds=5)
    source = ReplaySource([src], clock_ns=clock)
    recorder = Recorder(spool, source, segment_s=2.0, flush_s=0.5)
    outcomes = run(recorder)
    assert outcomes.count("rotated") == 2
    states = spool.entries()
    assert len(states) == 3
    assert spool.parts() == []
    original = read_log(src)
    segments = [read_log(spool.mcap_path(s.log)) for s in states]
    assert sum(len(s.imu) for s in segments) == len(original.imu)
    assert sum(len(s.radar) for s in segments) == len(original.radar)
    assert sum(len(s.images) for s in segments) == len(original.images)
    for seg in segments:  # each segment stands alone: calibration and all topics
        assert seg.camera_info is not None
        assert len(seg.static_transforms) == 2
        assert seg.duration_s <= 2.0
        assert seg.metadata["vehicle"] == spool.vehicle
    # re-timed: the first message is "now", spacing kept
    offset = segments[0].start_ns - original.start_ns
    assert segments[0].start_ns > START_NS
    assert segments[-1].end_ns - offset == original.end_ns


def test_keep_time_replays_the_recorded_stamps(spool: Spool, tmp_path: Path) -> None:
    src = write_log(tmp_path / "drive.mcap", seconds=1)
    run(Recorder(spool, ReplaySource([src], retime=False), segment_s=10))
    (state,) = spool.entries()
    assert inspect_log(spool.mcap_path(state.log)).start_ns == START_NS


def test_two_files_replay_one_after_the_other(spool: Spool, tmp_path: Path, clock: Clock) -> None:
    a = write_log(tmp_path / "a.mcap", seconds=1)
    b = write_log(tmp_path / "b.mcap", seconds=1, seed=1)
    stamps = [m.t_ns for m in ReplaySource([a, b], clock_ns=clock)]
    assert stamps == sorted(stamps)
    assert len(stamps) == 2 * len(list(ReplaySource([a])))


def test_realtime_replay_sleeps_to_the_recorded_pace(tmp_path: Path) -> None:
    src = write_log(tmp_path / "a.mcap", seconds=1)
    now = [10**18]

    def sleep(s: float) -> None:
        now[0] += int(s * 1e9)

    source = ReplaySource([src], realtime=True, clock_ns=lambda: now[0], sleep=sleep)
    last = max(m.t_ns for m in source)
    assert now[0] == last


def test_a_file_that_is_not_mcap_is_a_source_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log")
    with pytest.raises(SourceError, match=r"bad\.mcap"):
        list(ReplaySource([bad]))


def test_a_segment_cut_by_a_crash_is_salvaged_up_to_the_cut(spool: Spool, tmp_path: Path) -> None:
    part = spool.part_path("car-1-20250101T000000-0000")
    write_log(part, seconds=3)
    data = part.read_bytes()
    part.write_bytes(data[: int(len(data) * 0.6)])
    (recovered,) = Recorder(spool, []).recover()
    assert recovered.outcome == "salvaged"
    assert recovered.messages > 0
    assert spool.parts() == []
    (state,) = spool.entries()
    assert state.source == "salvage"
    salvaged = read_log(spool.mcap_path(state.log))
    assert 0 < len(salvaged.imu) < 300
    assert salvaged.metadata  # the visc metadata record survives


def test_a_segment_with_nothing_to_salvage_is_set_aside_with_a_reason(spool: Spool) -> None:
    part = spool.part_path("car-1-20250101T000000-0001")
    part.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 5)
    (recovered,) = Recorder(spool, []).recover()
    assert recovered.outcome == "set_aside"
    (moved,) = spool.broken_files()
    reason = json.loads(moved.with_name(moved.name + ".reason.json").read_text())
    assert reason["log"] == "car-1-20250101T000000-0001"
    assert reason["reason"]
    assert spool.entries() == []


def test_recover_sweeps_temporaries_of_cut_writes_once_older_than_an_import(
    spool: Spool, clock: Clock
) -> None:
    cut = [temp_name(d / "x.mcap") for d in (spool.recording, spool.ready, spool.broken)]
    for path in cut:
        path.write_bytes(b"half a write")
        os.utime(path, ns=(clock.ns, clock.ns))  # written now, by the spool's clock
    Recorder(spool, []).recover()
    assert all(p.exists() for p in cut)  # young: maybe an import under way in another process
    clock.ns += ORPHAN_AGE_NS + 10**9
    Recorder(spool, []).recover()
    assert not any(p.exists() for p in cut)


def test_a_full_spool_pauses_recording_dropping_messages_loudly(
    spool: Spool, tmp_path: Path, clock: Clock, caplog: pytest.LogCaptureFixture
) -> None:
    src = write_log(tmp_path / "drive.mcap", seconds=2)
    recorder = Recorder(spool, ReplaySource([src], clock_ns=clock), segment_s=60)
    for _ in range(100):
        recorder.step()
    recorder.paused.set()
    with caplog.at_level("INFO", logger="visc.edge"):
        for _ in range(50):
            assert recorder.step().outcome == "dropped"
        assert len(spool.entries()) == 1  # the open segment was closed, not lost
        recorder.paused.clear()
        run(recorder)
    assert recorder.dropped == 50
    names = [getattr(r, "event", "") for r in caplog.records]
    assert "recording_paused" in names
    assert "recording_resumed" in names
    assert len(spool.entries()) == 2
    second = read_log(spool.mcap_path(spool.entries()[1].log))
    assert second.camera_info is not None  # calibration carried into the resumed segment


def test_topics_of_a_real_bag_can_be_mapped(spool: Spool, tmp_path: Path) -> None:
    src = write_log(tmp_path / "drive.mcap", seconds=1)
    mapped = TopicNames(imu="/imu", radar="/radar/points")
    assert {m.role for m in ReplaySource([src], mapped)} >= {"imu", "radar", "image"}
