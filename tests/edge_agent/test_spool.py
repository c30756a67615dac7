"""The spool: state sidecars, adoption, imports, removal, ids, usage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edge_agent import ranges
from edge_agent.errors import LogMissingError, SpoolError
from edge_agent.spool import ORPHAN_AGE_NS, Spool
from edge_agent.state import SpoolLogState, read_state
from shared.ids import sha256_file, validate_id
from tests.edge_agent.conftest import CHUNK, VEHICLE, Clock
from tests.edge_agent.logs import write_log


def test_added_file_gets_a_recorded_state_with_its_hash(spool: Spool, tmp_path: Path) -> None:
    src = write_log(tmp_path / "bag.mcap", seconds=1)
    state = spool.add_file(src, priority=3, pinned=True)
    assert state.state == "recorded"
    assert state.sha256 == sha256_file(src)
    assert state.size == src.stat().st_size
    assert state.n_chunks == -(-state.size // CHUNK)
    assert (state.priority, state.pinned, state.source) == (3, True, "import")
    assert state.origin == "bag.mcap"
    assert read_state(spool.state_path(state.log)) == state
    assert spool.mcap_path(state.log).read_bytes() == src.read_bytes()


def test_a_log_without_sidecar_is_adopted_on_scan(spool: Spool, tmp_path: Path) -> None:
    write_log(spool.ready / "car-1-x-0001.mcap", seconds=1)
    (entry,) = spool.entries()
    assert entry.log == "car-1-x-0001"
    assert entry.source == "adopted"
    assert spool.state_path(entry.log).exists()


def test_a_corrupt_sidecar_is_replaced_by_a_fresh_state(spool: Spool, tmp_path: Path) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=1))
    spool.state_path(state.log).write_text("{not json")
    again = spool.state(state.log)
    assert again.sha256 == state.sha256
    assert again.state == "recorded"


def test_update_persists_acks_and_state(spool: Spool, tmp_path: Path) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=1))
    spool.update(state.log, acked=ranges.add(state.acked, 2), state="uploading")
    spool.update(state.log, acked=ranges.add(spool.state(state.log).acked, 3))
    doc = json.loads(spool.state_path(state.log).read_text())
    assert doc["schema_version"] == 1
    assert doc["state"] == "uploading"
    assert doc["acked"] == [[2, 4]]


def test_remove_deletes_log_and_sidecar(spool: Spool, tmp_path: Path) -> None:
    a = spool.add_file(write_log(tmp_path / "a.mcap", seconds=1))
    assert spool.remove(a.log) > 0
    assert not spool.mcap_path(a.log).exists()
    assert not spool.state_path(a.log).exists()
    with pytest.raises(LogMissingError):
        spool.state(a.log)


def test_orphan_sidecars_go_when_uploaded_or_stale_but_not_while_an_import_is_under_way(
    spool: Spool, tmp_path: Path, clock: Clock
) -> None:
    logs = [
        spool.add_file(write_log(tmp_path / f"{i}.mcap", seconds=0.2, seed=i)) for i in range(3)
    ]
    spool.update(logs[0].log, state="committed")
    for s in logs:  # each log gone, its sidecar left (an interrupted eviction or import)
        spool.mcap_path(s.log).unlink()
    assert spool.entries() == []
    assert not spool.state_path(logs[0].log).exists()  # on the server: dropped at once
    assert spool.state_path(logs[1].log).exists()  # maybe an import between its steps
    clock.ns += ORPHAN_AGE_NS + 1
    spool.entries()
    assert list(spool.ready.iterdir()) == []


def test_new_log_ids_are_valid_and_unused(spool: Spool) -> None:
    first = spool.new_log_id()
    validate_id(first)
    assert first.startswith(f"{VEHICLE}-")
    assert first.endswith("-0000")
    spool.part_path(first).write_bytes(b"x")
    second = spool.new_log_id()
    assert second != first


def test_add_file_refuses_an_existing_log_id(spool: Spool, tmp_path: Path) -> None:
    src = write_log(tmp_path / "a.mcap", seconds=1)
    spool.add_file(src, log="fixed")
    with pytest.raises(SpoolError, match="already in the spool"):
        spool.add_file(src, log="fixed")


def test_set_aside_keeps_the_file_with_a_reason(spool: Spool) -> None:
    part = spool.recording / "x.mcap.part"
    part.write_bytes(b"garbage")
    moved = spool.set_aside(part, "not mcap")
    assert moved.read_bytes() == b"garbage"
    reason = json.loads(moved.with_name(moved.name + ".reason.json").read_text())
    assert reason["reason"] == "not mcap"
    assert spool.broken_files() == [moved]


def test_usage_counts_every_file(spool: Spool, tmp_path: Path) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=1))
    (spool.recording / "y.mcap.part").write_bytes(b"z" * 100)
    sidecar = spool.state_path(state.log).stat().st_size
    assert spool.usage_bytes() == state.size + sidecar + 100


def test_state_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError, match="extra"):
        SpoolLogState.model_validate(
            {
                "log": "a",
                "vehicle": "v",
                "sha256": "0" * 64,
                "size": 1,
                "chunk_size": 1,
                "created_ns": 0,
                "surprise": 1,
            }
        )


@pytest.mark.parametrize(
    ("given", "n", "missing"),
    [([], 3, [0, 1, 2]), ([[0, 2]], 3, [2]), ([[1, 2], [0, 1]], 2, []), ([[5, 9]], 3, [0, 1, 2])],
)
def test_ranges_missing(given: list[list[int]], n: int, missing: list[int]) -> None:
    assert ranges.missing(given, n) == missing
    assert ranges.count(given, n) == n - len(missing)


def test_ranges_merge_adjacent_and_overlapping() -> None:
    assert ranges.merge([(3, 4), (0, 2), (2, 3), (6, 8), (7, 9)]) == ((0, 4), (6, 9))


def test_a_long_vehicle_id_still_gives_valid_log_ids(tmp_path: Path) -> None:
    vehicle = "v" * 64
    log = Spool(tmp_path / "s", vehicle, CHUNK).new_log_id()
    assert validate_id(log) == log
    assert log.startswith("v" * 40)
