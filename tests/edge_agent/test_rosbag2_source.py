"""``--rosbag2``: closed splits adopted, open ones left alone, cut ones salvaged, all recorded
into contract segments (splits written by rosbags' writer, MCAP storage)."""

from __future__ import annotations

import itertools
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from edge_agent.recorder import Recorder
from edge_agent.rosbag2_source import STATE_FILE, Rosbag2Source, Split, scan
from edge_agent.spool import Spool
from shared.logs import BODY_FRAME, RADAR_FRAME, read_log
from shared.logs.importers import ImportOptions
from tests.edge_agent.ros2_messages import (
    CAMERA_Z,
    MAPPING,
    NS,
    RADAR_X,
    T0,
    write_metadata,
    write_split,
)
from tests.shared.logs.bombs import tiny_claim_bomb

OPTIONS = ImportOptions(format="rosbag2", topics=MAPPING)


def source(
    root: Path, state: Path, now: float | None = None, delete_adopted: bool = False
) -> Rosbag2Source:
    """The source; ``now`` fixes its clock (the split ages it sees)."""
    clock = time.time if now is None else (lambda: now)
    return Rosbag2Source(
        root, state, OPTIONS, settle_s=10.0, delete_adopted=delete_adopted, clock=clock
    )


def names(splits: list[Split]) -> list[str]:
    return [s.path.name for s in splits]


def roles(src: Rosbag2Source) -> dict[str, int]:
    counts: dict[str, int] = {}
    for split in src.ready():
        for message in src.adopt(split):
            counts[message.role] = counts.get(message.role, 0) + 1
    return counts


def cut(path: Path, keep: float = 0.6) -> None:
    """What a crash leaves: the file ends mid-record, with no footer."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_closed_splits_are_adopted_and_the_open_one_waits_until_metadata_lists_it(
    tmp_path: Path,
) -> None:
    bag = tmp_path / "bags" / "drive"
    for i in range(3):
        write_split(bag, i, T0 + i * NS)
    src = source(bag, tmp_path / "state")
    assert names(src.ready()) == ["drive_0.mcap", "drive_1.mcap"]  # drive_2 may be open
    assert roles(src) == {"tf_static": 1, "camera_info": 2, "imu": 200, "radar": 20, "image": 20}
    assert src.ready() == []  # adopted; the last split is still not closed
    write_metadata(bag)  # the bag closed
    assert names(src.ready()) == ["drive_2.mcap"]
    assert roles(src) == {"camera_info": 1, "imu": 100, "radar": 10, "image": 10}
    state = json.loads((tmp_path / "state" / STATE_FILE).read_text())
    assert state["adopted"] == {f"drive_{i}.mcap": "complete" for i in range(3)}
    assert source(bag, tmp_path / "state").ready() == []  # a restart adopts nothing twice


def test_after_a_restart_later_splits_still_get_the_first_splits_tf_static(
    tmp_path: Path,
) -> None:
    bag = tmp_path / "drive"
    write_split(bag, 0, T0)
    write_split(bag, 1, T0 + NS)
    src = source(bag, tmp_path / "state")
    [first] = src.ready()
    list(src.adopt(first))
    write_metadata(bag)
    restarted = source(bag, tmp_path / "state")  # a new process: split 1 holds no /tf_static
    [second] = restarted.ready()
    messages = list(restarted.adopt(second))
    tf = [m for m in messages if m.role == "tf_static"]
    assert len(tf) == 1
    assert messages.index(tf[0]) == 0
    radar = {t.child: t.T for t in tf[0].record}[RADAR_FRAME]
    assert np.allclose(radar[:3, 3], [RADAR_X, 0.0, 0.0])


def test_a_split_without_footer_waits_to_settle_then_is_salvaged(tmp_path: Path) -> None:
    bag = tmp_path / "drive"
    first = write_split(bag, 0, T0)
    write_split(bag, 1, T0 + NS)
    cut(first)
    mtime = first.stat().st_mtime
    [split, last] = scan(bag)
    assert (split.closed, split.complete, last.closed) == (True, False, False)
    assert source(bag, tmp_path / "state", now=mtime + 1).ready() == []  # may be finishing
    src = source(bag, tmp_path / "state", now=mtime + 11)
    assert names(src.ready()) == ["drive_0.mcap"]
    got = roles(src)
    assert 0 < got["imu"] < 100
    assert got["tf_static"] == 1
    assert src.adopted == {"drive_0.mcap": "salvaged"}


def test_a_bag_a_crash_left_open_is_closed_by_the_next_recording(tmp_path: Path) -> None:
    root = tmp_path / "bags"
    crashed = write_split(root / "rosbag2_a", 0, T0)
    cut(crashed)
    newer = write_split(root / "rosbag2_b", 0, T0 + 10 * NS)
    os.utime(crashed, (1_000.0, 1_000.0))  # written before the new recording started
    os.utime(newer, (2_000.0, 2_000.0))
    src = source(root, tmp_path / "state", now=2_001.0)
    assert [s.path for s in src.ready()] == [crashed]  # the new bag's split may be open
    assert roles(src)["imu"] > 0
    assert src.adopted == {"rosbag2_a/rosbag2_a_0.mcap": "salvaged"}


@pytest.mark.parametrize(
    "junk", [b"not an mcap file at all", tiny_claim_bomb()], ids=["not_mcap", "bomb"]
)
def test_a_split_that_is_not_mcap_or_a_bomb_is_refused_and_the_next_one_is_adopted(
    tmp_path: Path, junk: bytes
) -> None:
    bag = tmp_path / "drive"
    bag.mkdir()
    (bag / "drive_0.mcap").write_bytes(junk)
    write_split(bag, 1, T0 + NS)
    write_metadata(bag)
    src = source(bag, tmp_path / "state", now=1e12)
    assert roles(src) == {"camera_info": 1, "imu": 100, "radar": 10, "image": 10}
    assert src.adopted == {"drive_0.mcap": "refused", "drive_1.mcap": "complete"}


def test_delete_adopted_removes_a_split_once_recorded_but_never_a_refused_one(
    tmp_path: Path,
) -> None:
    bag = tmp_path / "drive"
    bag.mkdir()
    (bag / "drive_0.mcap").write_bytes(b"junk")
    write_split(bag, 1, T0)
    write_metadata(bag)
    src = source(bag, tmp_path / "state", now=1e12, delete_adopted=True)
    roles(src)
    assert sorted(p.name for p in bag.iterdir()) == ["drive_0.mcap", "metadata.yaml"]


def test_an_unreadable_state_file_is_a_source_error(tmp_path: Path) -> None:
    from edge_agent.errors import SourceError

    (tmp_path / STATE_FILE).write_text("{")
    with pytest.raises(SourceError, match="unreadable rosbag2 state"):
        source(tmp_path, tmp_path)


def test_the_recorder_writes_the_splits_as_contract_segments(tmp_path: Path, spool: Spool) -> None:
    bag = tmp_path / "drive"
    for i in range(2):
        write_split(bag, i, T0 + i * NS)
    write_metadata(bag)
    src = source(bag, spool.root)
    stream = itertools.chain.from_iterable(src.adopt(s) for s in src.ready())
    recorder = Recorder(spool, stream, segment_s=60.0)
    while recorder.step().outcome != "end":
        pass
    [state] = spool.entries()
    log = read_log(spool.mcap_path(state.log))
    assert len(log.imu) == 200
    assert len(log.radar) == 20
    assert log.imu.frame_id == BODY_FRAME
    assert {f.frame_id for f in log.radar} == {RADAR_FRAME}
    assert log.imu.t_ns[0] == T0 + 1_000_000  # the sensors' own stamps
    assert len(log.images) == 20
    calibration = log.calibration
    assert np.allclose(calibration.T_body_radar[:3, 3], [RADAR_X, 0.0, 0.0])
    assert np.allclose(calibration.T_body_camera[:3, 3], [0.0, 0.0, CAMERA_Z])
    assert state.source == "recorder"
