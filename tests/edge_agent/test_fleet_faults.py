"""End to end with real processes, under faults: a router restart mid-upload, and a kill -9 of
the edge mid-recording (the cut segment is salvaged on restart and uploaded)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.edge_agent.logs import write_log
from tests.edge_agent.processes import Fleet, running_fleet, sha256_of
from tests.waiting import wait_until

fleet = pytest.fixture(scope="module")(running_fleet)


def check_stored(fleet: Fleet, vehicle: str) -> dict[str, dict[str, object]]:
    states = fleet.states(vehicle)
    stored = fleet.stored(vehicle)
    committed = {log for log, s in states.items() if s["state"] == "committed"}
    assert set(stored) == committed  # one object per committed log, nothing else
    for log in committed:
        assert stored[log] == states[log]["sha256"]
        assert stored[log] == sha256_of(fleet.spool(vehicle) / "ready" / f"{log}.mcap")
    return states


def test_router_restart_mid_upload_then_the_upload_completes(fleet: Fleet, tmp_path: Path) -> None:
    vehicle = "car-r"
    files = [write_log(tmp_path / f"r{i}.mcap", seconds=3, seed=i) for i in range(2)]
    edge = fleet.edge(vehicle, edge__bandwidth_bytes_s=80_000)
    ids = fleet.enqueue(vehicle, *files)
    edge.start("edge_started")

    def started() -> bool:
        acked = fleet.states(vehicle).get(ids[0], {}).get("acked", [])
        return sum(b - a for a, b in acked) >= 2

    wait_until(started, timeout_s=90.0, message="the upload under way")
    fleet.router.kill()
    assert not fleet.all_on_server(vehicle, ids)
    fleet.router.start("router_started")
    wait_until(
        lambda: fleet.all_on_server(vehicle, ids), timeout_s=90.0, message="every log uploaded"
    )
    states = check_stored(fleet, vehicle)
    assert all(states[log]["state"] == "committed" for log in ids)
    assert "upload_failed" in edge.output()  # it noticed, backed off, and went on
    assert edge.terminate() == 0


def test_kill9_mid_recording_salvages_the_cut_segment_and_uploads_it(
    fleet: Fleet, tmp_path: Path
) -> None:
    vehicle = "car-s"
    drive = write_log(tmp_path / "drive.mcap", seconds=6)
    edge = fleet.edge(vehicle, edge__segment_s=1.5, edge__flush_s=0.2)
    edge.start("edge_started", "--replay", str(drive))
    recording = fleet.spool(vehicle) / "recording"

    def cut_worth_salvaging() -> bool:
        ready = list((fleet.spool(vehicle) / "ready").glob("*.mcap"))
        parts = list(recording.glob("*.mcap.part"))
        return len(ready) >= 1 and any(p.stat().st_size > 60_000 for p in parts)  # ~1 s

    wait_until(cut_worth_salvaging, timeout_s=90.0, message="a segment half written")
    edge.kill()
    (part,) = recording.glob("*.mcap.part")
    cut_log = part.name.removesuffix(".mcap.part")

    edge.start("edge_started")  # no source now: recover, then upload what is there
    assert "segment_salvaged" in edge.output()
    assert list(recording.glob("*.mcap.part")) == []

    def settled() -> bool:
        states = fleet.states(vehicle)
        return bool(states) and all(
            s["state"] in ("committed", "quarantined") for s in states.values()
        )

    wait_until(settled, timeout_s=90.0, message="every segment on the server")
    states = check_stored(fleet, vehicle)
    assert states[cut_log]["source"] == "salvage"
    assert states[cut_log]["state"] == "committed"
    assert all(s["state"] == "committed" for s in states.values()), json.dumps(states)
    assert edge.terminate() == 0
