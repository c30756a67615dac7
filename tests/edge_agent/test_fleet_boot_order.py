"""A vehicle that boots before its router records at once, keeps trying to connect, then uploads."""

from __future__ import annotations

from pathlib import Path

from tests.edge_agent.logs import write_log
from tests.edge_agent.processes import Fleet, sha256_of
from tests.waiting import wait_until


def test_an_edge_started_before_the_router_connects_once_it_is_up(tmp_path: Path) -> None:
    fleet = Fleet(tmp_path / "fleet")
    try:
        vehicle = "car-boot"
        edge = fleet.edge(vehicle)
        log = fleet.enqueue(vehicle, write_log(tmp_path / "b.mcap", seconds=2, seed=7))[0]
        edge.start("edge_connect_failed")  # no router yet: it says so and keeps trying
        assert edge.proc is not None
        assert edge.proc.poll() is None
        fleet.start()
        wait_until(
            lambda: fleet.all_on_server(vehicle, [log]), timeout_s=90.0, message="the log committed"
        )
        stored = fleet.stored(vehicle)
        assert stored[log] == sha256_of(fleet.spool(vehicle) / "ready" / f"{log}.mcap")
        assert edge.terminate() == 0
    finally:
        fleet.stop()


def test_an_edge_with_no_router_records_at_once_and_uploads_the_segments_once_it_is_up(
    tmp_path: Path,
) -> None:
    fleet = Fleet(tmp_path / "fleet")
    try:
        vehicle = "car-offline"
        drive = write_log(tmp_path / "drive.mcap", seconds=4, seed=3)
        edge = fleet.edge(vehicle, edge__segment_s=1.0, edge__flush_s=0.2)
        edge.start("edge_connect_failed", "--replay", str(drive))  # no router, no ingest
        wait_until(
            lambda: "segment_closed" in edge.output(),
            timeout_s=90.0,
            message="the drive recorded offline",
        )
        wait_until(
            lambda: _recorded(fleet, vehicle) >= 3, timeout_s=30, message="every segment closed"
        )
        recorded = fleet.states(vehicle)
        assert all(doc["state"] == "recorded" for doc in recorded.values())  # nothing sent yet
        assert "edge_online" not in edge.output()
        fleet.start()  # the router and the ingest come up later
        logs = sorted(recorded)
        wait_until(
            lambda: fleet.all_on_server(vehicle, logs),
            timeout_s=90.0,
            message="the segments committed",
        )
        assert "edge_online" in edge.output()
        stored = fleet.stored(vehicle)
        ready = fleet.spool(vehicle) / "ready"
        for log in logs:
            assert stored[log] == sha256_of(ready / f"{log}.mcap")
        assert edge.terminate() == 0
    finally:
        fleet.stop()


def _recorded(fleet: Fleet, vehicle: str) -> int:
    """Segments closed in the spool (state sidecars), none still being written."""
    recording = list((fleet.spool(vehicle) / "recording").glob("*.part"))
    return len(fleet.states(vehicle)) if not recording else 0


def test_an_edge_stopped_while_it_cannot_reach_a_router_closes_its_segment_and_exits_0(
    tmp_path: Path,
) -> None:
    fleet = Fleet(tmp_path / "fleet")  # never started: no router at all
    try:
        vehicle = "car-stop"
        drive = write_log(tmp_path / "drive.mcap", seconds=6, seed=5)
        edge = fleet.edge(vehicle, edge__segment_s=1.0, edge__flush_s=0.2)
        edge.start("edge_connect_failed", "--replay", str(drive))
        wait_until(
            lambda: "segment_closed" in edge.output(), timeout_s=90.0, message="a segment recorded"
        )
        assert edge.terminate() == 0
        assert "edge_stopped" in edge.output()
        assert list((fleet.spool(vehicle) / "recording").glob("*.part")) == []
        assert fleet.states(vehicle)  # what it recorded is in the spool, ready to upload
    finally:
        fleet.stop()
