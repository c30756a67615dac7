"""Foxglove's own TypeScript readers (@mcap/core, @foxglove/rosmsg2-serialization, under node)
read every message of a `visc sim` log, an edge-recorded log and a log of every type we write,
and see the topics, counts and field values that shared.logs and the ``mcap`` package see."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

from edge_agent.recorder import Recorder
from edge_agent.sources import ReplaySource
from edge_agent.spool import Spool
from shared.errors import UnavailableError
from shared.logs import LogWriter, salvage
from shared.logs.writer import Compression
from tests.foxglove.views import (
    SCRIPT,
    expected_messages,
    foxglove_read,
    mcap_view,
    node,
    shared_logs_counts,
    subset,
)
from tests.session_cache import built_once
from tests.shared.logs.builders import CASES
from tests.system_parts import part_missing
from visc.cli import main


def _build(work: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    args = ["sim", "--scenario", "campus-drone", "--seconds", "0.6", "--seed", "3"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([*args, "--out", str(work / "sim"), "--json"])
    if rc == UnavailableError.exit_code:  # no OpenGL (EGL) for the simulated camera
        (work / "unavailable").write_text(err.getvalue())
        return
    assert rc == 0, err.getvalue()
    (report,) = json.loads(out.getvalue())
    (work / "sim.path").write_text(report["mcap"])
    # The edge recorder replays the drive into a spool, flushing a chunk every 0.1 s.
    spool = Spool(work / "spool", "car-1", 4096)
    recorder = Recorder(spool, ReplaySource([Path(report["mcap"])]), segment_s=60, flush_s=0.1)
    while recorder.step().outcome != "end":
        pass
    (state,) = spool.entries()
    (work / "edge.path").write_text(str(spool.mcap_path(state.log)))


@pytest.fixture(scope="session")
def logs(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> dict[str, Path]:
    """The sim log and its edge recording, made once per test session."""
    work = built_once(tmp_path_factory, worker_id, "foxglove-logs", _build)
    if (work / "unavailable").exists():
        part_missing((work / "unavailable").read_text())
    return {name: Path((work / f"{name}.path").read_text()) for name in ("sim", "edge")}


def every_type_log(path: Path, compression: Compression) -> Path:
    """Five messages of each type the writer has, in small chunks."""
    with LogWriter(path, compression=compression, chunk_size=2048) as writer:
        for case in CASES:
            for t, record in case.samples():
                case.write(writer, t, record)
    return path


def assert_foxglove_agrees(path: Path) -> dict[str, Any]:
    """Foxglove's view of ``path`` equals the mcap package's and shared.logs'; returns it."""
    rc, report = foxglove_read(path)
    assert report["errors"] == []
    assert report["stream_complete"] is True
    assert rc == 0
    python = mcap_view(path)
    ours = shared_logs_counts(path)
    expected = expected_messages(path)
    topics = report["topics"]
    assert set(topics) == set(python) == set(ours) == set(expected)
    for topic, seen in topics.items():
        assert "schema_error" not in seen, (topic, seen.get("schema_error"))
        assert seen["decode_errors"] == [], topic
        assert seen["trailing_bytes"] == 0, topic  # the schema accounts for every byte
        assert seen["schema"] == python[topic]["schema"] == ours[topic][0]
        assert seen["schema_encoding"] == python[topic]["schema_encoding"] == "ros2msg"
        assert seen["message_encoding"] == python[topic]["message_encoding"] == "cdr"
        count = len(python[topic]["log_times"])
        assert seen["count"] == seen["stream_count"] == count == ours[topic][1]
        assert report["statistics"]["channel_message_counts"][topic] == str(count)
        assert seen["log_times"] == python[topic]["log_times"]
        assert len(seen["messages"]) == len(expected[topic]) == count
        for decoded, fields in zip(seen["messages"], expected[topic], strict=True):
            assert subset(decoded, fields) == fields, topic
    return report


def test_foxglove_reads_every_message_of_a_visc_sim_log(logs: dict[str, Path]) -> None:
    report = assert_foxglove_agrees(logs["sim"])
    assert report["profile"] == "ros2"
    assert report["chunk_compression"] == ["zstd"]
    assert set(report["topics"]) == {
        "/imu",
        "/camera/image/compressed",
        "/camera/camera_info",
        "/radar/points",
        "/tf_static",
    }
    cloud = report["topics"]["/radar/points"]["messages"][0]
    assert [f["name"] for f in cloud["fields"]] == ["x", "y", "z", "v_r", "rcs"]
    assert cloud["width"] > 0


def test_foxglove_reads_every_message_of_an_edge_recorded_log(logs: dict[str, Path]) -> None:
    report = assert_foxglove_agrees(logs["edge"])
    assert report["statistics"]["chunk_count"] > 1  # flushed every 0.1 s
    counts = {t: (s["schema"], s["count"]) for t, s in report["topics"].items()}
    assert counts == shared_logs_counts(logs["sim"])  # every message of the drive recorded


def test_foxglove_reads_a_recording_salvaged_after_a_crash(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    data = logs["edge"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # the power went mid-chunk
    report = salvage(cut, tmp_path / "salvaged.mcap")
    assert report.truncated
    seen = assert_foxglove_agrees(report.path_out)
    assert {t: s["count"] for t, s in seen["topics"].items()} == report.topics


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_foxglove_reads_every_message_type_we_write(
    tmp_path: Path, compression: Compression
) -> None:
    path = every_type_log(tmp_path / "all.mcap", compression)
    report = assert_foxglove_agrees(path)
    schemas = {s["schema"] for s in report["topics"].values()}
    assert schemas == {case.type_name for case in CASES}
    assert report["chunk_compression"] == ["" if compression == "none" else compression]
    assert report["statistics"]["chunk_count"] > 1


def test_the_foxglove_reader_refuses_a_chunk_over_its_bound(tmp_path: Path) -> None:
    path = every_type_log(tmp_path / "all.mcap", "zstd")
    rc, report = foxglove_read(path, "--max-chunk-bytes", "100")
    assert rc == 1
    assert any("over the 100-byte limit" in e for e in report["errors"])


def test_the_foxglove_reader_exits_2_on_a_missing_file(tmp_path: Path) -> None:
    done = subprocess.run(
        [node(), str(SCRIPT), str(tmp_path / "none.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    assert "none.mcap" in done.stderr
