"""Poison uploads (issue 15, defect 4): a log that can never commit is quarantined and the vehicle
stops; a transient failure is retried until the log commits.

The vehicle is the edge agent's real uploader (spool, signed requests, checked replies), the
server the real ingest service; each ``step()`` is one pass of the uploader's loop (the loop
backs off between failed passes).
"""

from __future__ import annotations

import logging
import os
import signal
import struct
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from mcap.writer import Writer

from edge_agent.ingest_client import IngestClient
from edge_agent.spool import Spool
from edge_agent.uploader import StepResult, Uploader
from shared.catalog import LogState
from shared.store import log_key, quarantine_key
from tests.ingest.conftest import Fleet
from tests.servers.s3 import S3Server

VEHICLE = "car-a"
CHUNK = 16 * 1024


def edge_uploader(fleet: Fleet, tmp_path: Path, log: Path) -> tuple[Uploader, Spool, str]:
    spool = Spool(tmp_path / "spool", VEHICLE, CHUNK)
    state = spool.add_file(log)
    client = IngestClient(fleet.session, fleet.signer(VEHICLE), timeout_s=20.0)
    return Uploader(spool, client), spool, state.log


def steps_until_settled(up: Uploader, limit: int) -> list[StepResult]:
    """Run the uploader's steps until its queue is empty (at most ``limit`` steps)."""
    results = []
    while len(results) < limit:
        results.append(up.step())
        if results[-1].outcome == "idle":
            return results
    raise AssertionError(f"still uploading after {limit} steps: {results}")


def stamped_past_int64(path: Path) -> Path:
    """A well-formed MCAP whose one message is stamped 2^64 - 1 ns: the catalog (an SQLite
    INTEGER is int64) raises OverflowError registering it, at every commit."""
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channel = writer.register_channel("/note", "cdr", schema)
        empty_string = b"\x00\x01\x00\x00\x01\x00\x00\x00\x00"  # CDR header, length 1, NUL
        writer.add_message(channel, log_time=2**64 - 1, data=empty_string, publish_time=0)
        writer.finish()
    return path


def test_a_log_whose_commit_fails_internally_every_time_ends_quarantined_and_the_vehicle_stops(
    fleet: Fleet, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    up, spool, log = edge_uploader(fleet, tmp_path, stamped_past_int64(tmp_path / "poison.mcap"))
    attempts = fleet.settings.ingest.max_commit_attempts
    with caplog.at_level(logging.INFO), up:
        results = steps_until_settled(up, attempts + 3)
    outcomes = [r.outcome for r in results]
    assert outcomes == ["failed"] * attempts + ["done", "idle"], results
    assert all("internal" in r.detail for r in results[:attempts])
    state = spool.state(log)
    assert state.state == "quarantined"
    assert state.reasons == (f"internal:OverflowError:{attempts} commits failed",)
    assert state.object_key == quarantine_key(VEHICLE, log)
    record = fleet.catalog.get_log(VEHICLE, log)
    assert record is not None
    assert record.state == LogState.QUARANTINED
    assert fleet.store.head(quarantine_key(VEHICLE, log)) is not None  # kept for a look
    assert not fleet.catalog.list_jobs()  # never labelled
    assert "upload_quarantined" in caplog.text
    # later commits of the same log are the duplicate answer, not a new failure
    assert fleet.uploader(VEHICLE).commit(log, up.client.ref(state)).duplicate


def flipped_chunk_header(source: Path, out: Path) -> Path:
    """An honest log with one bit flipped in its first chunk's header: the top bit of the
    chunk's uncompressed size (it then claims 2^63 bytes more than it holds)."""
    data = bytearray(source.read_bytes())
    pos = 8  # past the magic: records are opcode (1 byte), length (uint64), body
    while data[pos] != 0x06:  # the first Chunk record
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    size_field = pos + 9 + 16  # message start and end times, then uncompressed_size
    data[size_field + 7] ^= 0x80
    out.write_bytes(data)
    return out


def test_a_flipped_bit_in_a_chunk_header_is_refused_and_the_vehicle_stops_retrying(
    fleet: Fleet, tmp_path: Path, good_log: Path
) -> None:
    bad = flipped_chunk_header(good_log, tmp_path / "flipped.mcap")
    up, spool, log = edge_uploader(fleet, tmp_path, bad)
    with up:
        results = steps_until_settled(up, fleet.settings.ingest.max_commit_attempts + 3)
    assert [r.outcome for r in results][-2:] == ["done", "idle"], results
    state = spool.state(log)
    assert state.state == "quarantined"
    assert state.reasons
    record = fleet.catalog.get_log(VEHICLE, log)
    assert record is not None
    assert record.state == LogState.QUARANTINED
    assert not fleet.catalog.list_jobs()


@contextmanager
def paused(server: S3Server) -> Iterator[None]:
    """The S3 server stops answering (SIGSTOP) until the block ends."""
    os.kill(server.process.pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(server.process.pid, signal.SIGCONT)


def test_a_store_outage_is_retried_and_the_log_committed_later(
    make_fleet: Callable[..., Fleet],
    s3_server: S3Server,
    s3_settings: Callable[..., object],
    tmp_path: Path,
    good_log: Path,
) -> None:
    fleet = make_fleet(store_settings=s3_settings(read_timeout_s=1.0, max_attempts=1))
    up, spool, log = edge_uploader(fleet, tmp_path, good_log)
    attempts = fleet.settings.ingest.max_commit_attempts
    with up:
        with paused(s3_server):
            outage = [up.step() for _ in range(attempts + 1)]  # more than a poison log gets
        assert [r.outcome for r in outage] == ["failed"] * (attempts + 1), outage
        assert all("unavailable" in r.detail for r in outage)
        assert spool.state(log).pending
        result = up.step()
    assert (result.outcome, result.detail) == ("done", "committed"), result
    assert spool.state(log).state == "committed"
    record = fleet.catalog.get_log(VEHICLE, log)
    assert record is not None
    assert record.state == LogState.STORED
    assert fleet.store.head(log_key(VEHICLE, log)) is not None
