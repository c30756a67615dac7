"""The labelling worker against a real SQLite catalog and a real file store."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from labeler.worker import Labeler, LabelWorker, Status, default_labeler, run_worker
from odometry.settings import OdometrySettings
from shared.catalog import Catalog, JobState, LogRecord, open_catalog
from shared.config import CatalogSettings
from shared.labels import CAMERA_BLIND, NO_DYNAMIC, RADAR_GAP, LabelShard, read_shard
from shared.logs import read_log
from shared.store import FileStore, label_key, log_key
from supervision import SupervisionConfig, label_log
from supervision.config import LABELER_VERSION
from tests.labeler.logs import no_images, rewritten_log
from tests.labeler.worker.jobs import queue_log
from tests.supervision.drives import Drive, with_blinded_images, without_movers

KEY_HEX = "11" * 32
VEHICLE = "sim-drone-000"


@pytest.fixture
def catalog(tmp_path: Path) -> Iterator[Catalog]:
    cat = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}"))
    cat.add_vehicle(VEHICLE, KEY_HEX)
    yield cat
    cat.close()


@pytest.fixture
def store(tmp_path: Path) -> FileStore:
    return FileStore(tmp_path / "store")


def _add_log(catalog: Catalog, store: FileStore, log: str, path: Path, attempts: int = 2) -> None:
    queue_log(catalog, store, VEHICLE, log, path, attempts)


def _truth_labeler(drive: Drive) -> Labeler:
    config = SupervisionConfig(flow_preset="fast")

    def label(path: Path, vehicle: str, log: str) -> LabelShard:
        return label_log(path, drive.trajectory(), config, log_id=log, vehicle_id=vehicle)

    return label


def _worker(catalog: Catalog, store: FileStore, drive: Drive) -> LabelWorker:
    return LabelWorker(catalog, store, "worker-test-1", labeler=_truth_labeler(drive), lease_s=30.0)


def test_worker_claims_labels_stores_and_completes_a_job(
    catalog: Catalog, store: FileStore, drive: Drive, tmp_path: Path
) -> None:
    _add_log(catalog, store, "drone-log-1", drive.mcap)
    worker = _worker(catalog, store, drive)
    outcome = worker.step()
    assert outcome.status == Status.DONE, outcome.error
    key = label_key(LABELER_VERSION, VEHICLE, "drone-log-1")
    assert outcome.key == key
    store.get_file(key, tmp_path / "back.npz")
    shard = read_shard(tmp_path / "back.npz")
    assert shard.log_id == "drone-log-1"
    assert shard.vehicle_id == VEHICLE
    assert len(shard) > 10
    record = catalog.get_labels(VEHICLE, "drone-log-1", LABELER_VERSION)
    assert record is not None
    assert record.object_key == key
    assert record.quality["pairs"] == len(shard)
    jobs = catalog.list_jobs()
    assert [j.state for j in jobs] == [JobState.DONE]
    assert worker.step().status == Status.IDLE


def test_a_corrupt_log_fails_at_once_with_its_reason_and_the_worker_goes_on(
    catalog: Catalog, store: FileStore, drive: Drive, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not an mcap file at all" * 10)
    _add_log(catalog, store, "bad-log", bad, attempts=2)
    _add_log(catalog, store, "good-log", drive.mcap)
    worker = _worker(catalog, store, drive)
    counts = run_worker(worker, threading.Event(), until_empty=True)
    assert counts == {"done": 1, "failed": 1, "idle": 1, "lost": 0}
    jobs = {j.log_id: j for j in catalog.list_jobs()}
    assert jobs["good-log"].state == JobState.DONE
    assert jobs["bad-log"].state == JobState.FAILED
    assert jobs["bad-log"].attempts == 1  # a stored log never changes: no retry of bad input
    assert jobs["bad-log"].error is not None
    assert "bad-log.mcap" in jobs["bad-log"].error


def test_a_stop_request_ends_the_loop_before_the_next_claim(
    catalog: Catalog, store: FileStore, drive: Drive
) -> None:
    _add_log(catalog, store, "drone-log-2", drive.mcap)
    stop = threading.Event()
    stop.set()
    counts = run_worker(_worker(catalog, store, drive), stop)
    assert sum(counts.values()) == 0
    assert catalog.list_jobs()[0].state == JobState.QUEUED


def test_the_lease_is_renewed_while_a_slow_log_is_labelled(
    catalog: Catalog, store: FileStore, drive: Drive
) -> None:
    _add_log(catalog, store, "drone-log-3", drive.mcap)
    renewed = threading.Event()
    inner = _truth_labeler(drive)

    def slow(path: Path, vehicle: str, log: str) -> LabelShard:
        before = catalog.list_jobs()[0].lease_expires_at
        for _ in range(200):  # wait for a renewal (event-driven: check the catalog)
            job = catalog.list_jobs()[0]
            if job.lease_expires_at != before:
                renewed.set()
                break
            threading.Event().wait(0.02)
        return inner(path, vehicle, log)

    worker = LabelWorker(
        catalog, store, "worker-test-2", labeler=slow, lease_s=30.0, renew_every_s=0.05
    )
    assert worker.step().status == Status.DONE
    assert renewed.is_set()


def test_a_job_for_another_labeler_version_is_left_for_a_worker_of_that_version(
    catalog: Catalog, store: FileStore, drive: Drive
) -> None:
    key = log_key(VEHICLE, "drone-log-4")
    info = store.put_file(key, drive.mcap)
    catalog.register_log(LogRecord(VEHICLE, "drone-log-4", key, info.sha256, info.size))
    job = catalog.enqueue_job(VEHICLE, "drone-log-4", labeler_version="v9", max_attempts=1)
    assert _worker(catalog, store, drive).step().status == Status.IDLE
    left = catalog.get_job(job.job_id)
    assert left is not None
    assert (left.state, left.attempts) == (JobState.QUEUED, 0)
    assert catalog.get_labels(VEHICLE, "drone-log-4", "v9") is None


def test_the_default_labeler_labels_with_the_odometry_pipeline(
    catalog: Catalog, store: FileStore, drive: Drive
) -> None:
    _add_log(catalog, store, "drone-log-5", drive.mcap)
    labeler = default_labeler(SupervisionConfig(flow_preset="fast"))
    outcome = LabelWorker(catalog, store, "worker-test-3", labeler=labeler).step()
    assert outcome.status == Status.DONE, outcome.error
    assert outcome.quality["pairs"] > 10


def test_the_default_labeler_runs_the_odometry_settings_it_is_given(drive: Drive) -> None:
    """``labeler.odometry`` reaches the worker's labelling: without the radar's Doppler (a
    factor of the default VIO) this 2.4 s drone log is labelled from another trajectory."""
    fast = SupervisionConfig(flow_preset="fast")
    with_doppler = default_labeler(fast)(drive.mcap, VEHICLE, "drone-log-6")
    without = default_labeler(fast, settings=OdometrySettings(use_doppler=False))
    no_doppler = without(drive.mcap, VEHICLE, "drone-log-6")
    assert len(with_doppler) > 10
    assert len(no_doppler) > 10
    a, b = with_doppler.arrays["pair_T_21"], no_doppler.arrays["pair_T_21"]
    assert a.shape != b.shape or not np.allclose(a, b, rtol=0, atol=1e-9)


def test_logs_missing_things_give_flagged_labels_or_a_clear_failure_never_a_crash(
    catalog: Catalog, store: FileStore, drive: Drive, tmp_path: Path
) -> None:
    log = read_log(drive.mcap)
    odd = {
        "no-camera": rewritten_log(log, tmp_path / "a.mcap", image=no_images),
        "radar-gap": rewritten_log(log, tmp_path / "b.mcap", radar=[*range(5), *range(6, 12)]),
        "blinded": with_blinded_images(log, tmp_path / "c.mcap", first=8, last=16),
        "no-movers": without_movers(log, drive.truth, tmp_path / "d.mcap"),
        "no-radar": rewritten_log(log, tmp_path / "e.mcap", radar=[]),
    }
    for name, path in odd.items():
        _add_log(catalog, store, name, path, attempts=3)
    counts = run_worker(_worker(catalog, store, drive), threading.Event(), until_empty=True)
    assert counts == {"done": 4, "failed": 1, "idle": 1, "lost": 0}
    jobs = {j.log_id: j for j in catalog.list_jobs()}
    failed = jobs["no-radar"]
    assert (failed.state, failed.attempts) == (JobState.FAILED, 1)
    assert failed.error is not None
    assert "NoRadarError" in failed.error
    assert "radar frames" in failed.error
    expect = {
        "no-camera": CAMERA_BLIND,
        "radar-gap": RADAR_GAP,
        "blinded": CAMERA_BLIND,
        "no-movers": NO_DYNAMIC,
    }
    for name, flag in expect.items():
        store.get_file(label_key(LABELER_VERSION, VEHICLE, name), tmp_path / f"{name}.npz")
        flags = read_shard(tmp_path / f"{name}.npz").arrays["pair_flags"]
        assert np.any(flags & int(flag)), name
