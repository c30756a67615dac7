"""End to end with real processes: ``visc router``, ``visc ingest``, ``visc edge run``.

Several vehicles upload at once and every stored object's sha256 equals the edge's file; a
kill -9 of an edge mid-upload, then a restart, completes the upload with nothing lost and no
duplicate.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.edge_agent.logs import write_log
from tests.edge_agent.processes import Fleet, running_fleet, sha256_of
from tests.waiting import wait_until

fleet = pytest.fixture(scope="module")(running_fleet)


def spooled_sha(fleet: Fleet, vehicle: str, log: str) -> str:
    return sha256_of(fleet.spool(vehicle) / "ready" / f"{log}.mcap")


def test_several_vehicles_upload_at_once_and_every_object_matches(
    fleet: Fleet, tmp_path: Path
) -> None:
    logs: dict[str, list[str]] = {}
    edges = []
    for n in range(3):
        vehicle = f"car-{n}"
        files = [
            write_log(tmp_path / f"{vehicle}-{i}.mcap", seconds=2, seed=10 * n + i)
            for i in range(2)
        ]
        edge = fleet.edge(vehicle)
        logs[vehicle] = fleet.enqueue(vehicle, *files)
        edges.append(edge.start())  # all at once
    for edge in edges:
        edge.wait_for("edge_started")
    wait_until(
        lambda: all(fleet.all_on_server(v, i) for v, i in logs.items()),
        timeout_s=90.0,
        message="every vehicle uploaded",
    )
    for vehicle, ids in logs.items():
        states = fleet.states(vehicle)
        stored = fleet.stored(vehicle)
        assert sorted(stored) == sorted(ids)  # one object per log, nothing else
        for log in ids:
            assert states[log]["state"] == "committed"
            assert states[log]["object_key"] == f"logs/{vehicle}/{log}.mcap"
            assert stored[log] == states[log]["sha256"] == spooled_sha(fleet, vehicle, log)
    for edge in edges:
        assert edge.terminate() == 0
        assert "edge_stopped" in edge.output()


def test_kill9_mid_upload_then_restart_completes_without_loss_or_duplicate(
    fleet: Fleet, tmp_path: Path
) -> None:
    vehicle = "car-k"
    files = [write_log(tmp_path / f"k{i}.mcap", seconds=3, seed=i) for i in range(2)]
    edge = fleet.edge(vehicle, cli=True, edge__bandwidth_bytes_s=60_000, edge__in_flight=3)
    ids = fleet.enqueue(vehicle, *files)
    edge.start("edge_started")

    def mid_upload() -> bool:
        first = fleet.states(vehicle).get(ids[0], {})
        acked = sum(b - a for a, b in first.get("acked", []))
        return first.get("state") == "uploading" and acked >= 2

    wait_until(mid_upload, timeout_s=90.0, message="the first log half uploaded")
    edge.kill()
    before = fleet.states(vehicle)
    assert before[ids[0]]["state"] == "uploading"
    assert fleet.stored(vehicle) == {}

    edge.settings["edge__bandwidth_bytes_s"] = 10_000_000
    edge.start("edge_started")
    wait_until(
        lambda: fleet.all_on_server(vehicle, ids), timeout_s=90.0, message="every log uploaded"
    )
    stored = fleet.stored(vehicle)
    assert sorted(stored) == sorted(ids)
    for log in ids:
        assert stored[log] == spooled_sha(fleet, vehicle, log)
    assert "upload_start" in edge.output()
    # the restart asked the server and sent only what it lacked: fewer chunks than the log has
    resumed = [line for line in edge.output().splitlines() if f"log={ids[0]}" in line]
    start = next(line for line in resumed if "upload_start" in line)
    chunks = int(start.split("chunks=")[1].split()[0])
    missing = int(start.split("missing=")[1].split()[0])
    assert missing < chunks
    assert edge.terminate() == 0
