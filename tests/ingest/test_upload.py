"""Whole uploads through the protocol on a real router: store, catalog, job, idempotence."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from shared.catalog import JobState, LogState
from shared.protocol import CommitReply, StatusReply
from shared.store import log_key
from tests.ingest.client import read_chunks, upload_ref
from tests.ingest.conftest import Fleet
from tests.ingest.logs import write_drive_log

CHUNK = 64 * 1024


def test_an_upload_is_stored_registered_and_queued_for_labelling(
    fleet: Fleet, good_log: Path
) -> None:
    reply = fleet.uploader("car-a").upload("log-1", good_log, CHUNK)
    assert reply == CommitReply("committed", log_key("car-a", "log-1"), (), duplicate=False)
    digest = hashlib.sha256(good_log.read_bytes()).hexdigest()
    assert fleet.store.get_bytes(reply.object_key) == good_log.read_bytes()
    record = fleet.catalog.get_log("car-a", "log-1")
    assert record is not None
    assert (record.sha256, record.state, record.size_bytes) == (
        digest, LogState.STORED, good_log.stat().st_size
    )  # fmt: skip
    assert record.duration_s == pytest.approx(4.99, abs=0.02)
    assert record.summary["topics"]["/imu"]["count"] == 500
    jobs = fleet.catalog.list_jobs()
    assert [(j.vehicle_id, j.log_id, j.state) for j in jobs] == [
        ("car-a", "log-1", JobState.QUEUED)
    ]
    assert not (fleet.settings.staging_dir / "car-a" / "log-1").exists()
    assert fleet.service.metrics.value("visc_ingest_logs_total", state="stored") == 1
    assert fleet.service.metrics.value("visc_ingest_chunk_bytes_total") == good_log.stat().st_size
    chunks = fleet.service.metrics.value("visc_ingest_chunks_total", result="stored")
    # every chunk durable before its ack: at most a data and a journal flush each
    assert 2 <= fleet.service.metrics.value("visc_ingest_fdatasync_total") <= 2 * chunks


def test_status_reports_held_chunks_and_the_upload_resumes_from_it(
    fleet: Fleet, good_log: Path
) -> None:
    up = fleet.uploader("car-a")
    ref = upload_ref(good_log, CHUNK)
    assert up.status("log-2", ref) == StatusReply("unknown", ref.n_chunks)
    sent = []
    for index, data in read_chunks(good_log, CHUNK):
        if index % 2 == 0:
            assert up.chunk("log-2", ref, index, data).stored
            sent.append(index)
    status = up.status("log-2", ref)
    assert status.state == "partial"
    assert status.held() == set(sent)
    assert status.missing() == [i for i in range(ref.n_chunks) if i not in sent]
    reply = up.upload("log-2", good_log, CHUNK)  # sends only the missing chunks, then commits
    assert reply.state == "committed"
    stored = fleet.service.metrics.value("visc_ingest_chunks_total", result="stored")
    assert stored == ref.n_chunks  # nothing was sent twice
    after = up.status("log-2", ref)
    assert (after.state, after.object_key) == ("committed", log_key("car-a", "log-2"))


def test_duplicate_chunks_and_commits_are_acknowledged_without_a_second_log(
    fleet: Fleet, good_log: Path
) -> None:
    up = fleet.uploader("car-a")
    ref = upload_ref(good_log, CHUNK)
    chunks = list(read_chunks(good_log, CHUNK))
    for index, data in chunks:
        assert up.chunk("log-3", ref, index, data).stored
    assert not up.chunk("log-3", ref, 0, chunks[0][1]).stored  # a retried chunk
    first = up.commit("log-3", ref)
    again = up.commit("log-3", ref)
    assert (first.duplicate, again.duplicate) == (False, True)
    assert again.object_key == first.object_key
    assert not up.chunk("log-3", ref, 1, chunks[1][1]).stored  # a late retry after the commit
    assert len(fleet.catalog.list_logs()) == 1
    assert len(fleet.catalog.list_jobs()) == 1
    assert list(fleet.store.list_keys("logs/")) == [log_key("car-a", "log-3")]


def test_several_vehicles_upload_at_once_and_every_object_matches_its_file(
    make_fleet: Callable[..., Fleet], tmp_path: Path
) -> None:
    fleet = make_fleet(workers=4)
    vehicles = [f"car-{i}" for i in range(4)]
    for v in vehicles[2:]:
        fleet.add_vehicle(v)
    vehicles = ["car-a", "car-b", *vehicles[2:]]
    logs = {
        v: write_drive_log(tmp_path / f"{v}.mcap", seed=i, seconds=3)
        for i, v in enumerate(vehicles)
    }

    def upload(vehicle: str) -> CommitReply:
        return fleet.uploader(vehicle).upload("drive-1", logs[vehicle], 32 * 1024)

    with ThreadPoolExecutor(len(vehicles)) as pool:
        replies = list(pool.map(upload, vehicles))
    assert all(r.state == "committed" for r in replies)
    for vehicle, path in logs.items():
        info = fleet.store.head(log_key(vehicle, "drive-1"))
        assert info is not None
        assert info.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert len(fleet.catalog.list_jobs()) == len(vehicles)


def test_a_log_committed_to_s3_is_a_multipart_object_with_the_files_hash(
    make_fleet: Callable[..., Fleet], s3_settings: Callable[..., object], tmp_path: Path
) -> None:
    fleet = make_fleet(store_settings=s3_settings())
    big = write_drive_log(tmp_path / "big.mcap", seconds=6, image_bytes=100_000)  # ~12 MB
    reply = fleet.uploader("car-a").upload("log-s3", big, 1 << 20)
    assert reply.state == "committed"
    info = fleet.store.head(reply.object_key)
    assert info is not None
    assert info.sha256 == hashlib.sha256(big.read_bytes()).hexdigest()
    assert info.size == big.stat().st_size


@pytest.mark.postgres
def test_an_upload_registers_in_a_postgresql_catalog(
    make_fleet: Callable[..., Fleet], postgres_url: str, good_log: Path
) -> None:
    fleet = make_fleet(catalog_url=postgres_url)
    up = fleet.uploader("car-a")
    assert up.upload("log-pg", good_log, CHUNK).state == "committed"
    assert up.upload("log-pg", good_log, CHUNK).duplicate
    record = fleet.catalog.get_log("car-a", "log-pg")
    assert record is not None
    assert record.state == LogState.STORED
    assert len(fleet.catalog.list_jobs()) == 1
