"""``kill -9`` of a real ``visc label --worker`` mid-job: after its lease expires a second worker
finishes the job; the catalog shows it done once, the store holds one shard.

Real processes, a real catalog (SQLite file, or PostgreSQL) and a real file store; the test waits
on the catalog's state and the processes' output, never on fixed sleeps.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from labeler.worker.drives import end_state_key
from shared.catalog import Catalog, Job, JobState, LogRecord, open_catalog
from shared.config import CatalogSettings
from shared.store import FileStore, label_key, log_key
from supervision.config import LABELER_VERSION
from tests.servers.visc import Process
from tests.supervision.drives import Drive
from tests.waiting import wait_until

KEY_HEX = "22" * 32
VEHICLE = "sim-drone-000"
LOG_ID = "drone-kill-1"
LEASE_S = 3.0  # short, so the killed worker's lease runs out within the test


@pytest.fixture
def catalog(catalog_url: str, tmp_path: Path) -> Iterator[Catalog]:
    """The catalog on each backend (``catalog_url``: tests/conftest.py), with the vehicle."""
    (tmp_path / "data").mkdir()  # the workers' DATA_DIR
    with open_catalog(CatalogSettings(url=catalog_url)) as opened:
        opened.add_vehicle(VEHICLE, KEY_HEX)
        yield opened


def _worker(name: str, data: Path, url: str) -> Process:
    args = ["label", "--worker", "--worker-id", name, "--json"]
    return Process(name, data, args, catalog__url=url, catalog__lease_s=LEASE_S, log_format="json")


def _job(catalog: Catalog) -> Job:
    (job,) = catalog.list_jobs()
    return job


def test_a_killed_workers_job_is_finished_once_by_another_after_its_lease_expires(
    catalog: Catalog, catalog_url: str, drive: Drive, tmp_path: Path
) -> None:
    data = tmp_path / "data"
    store = FileStore(data / "store")
    info = store.put_file(log_key(VEHICLE, LOG_ID), drive.mcap)
    catalog.register_log(LogRecord(VEHICLE, LOG_ID, info.key, info.sha256, info.size))
    catalog.enqueue_job(VEHICLE, LOG_ID, max_attempts=3)

    first = _worker("w-killed", data, catalog_url).start()
    second = _worker("w-second", data, catalog_url)
    try:
        wait_until(
            lambda: _job(catalog).lease_owner == "w-killed",
            timeout_s=90.0,
            message="w-killed to hold the job",
        )
        first.kill()  # SIGKILL while labelling: no cleanup, the lease is simply left to run out
        held = _job(catalog)
        assert (held.state, held.attempts, held.lease_owner) == (JobState.RUNNING, 1, "w-killed")
        assert "label_done" not in first.output()
        assert list(store.list_keys("labels/")) == []

        second.start()
        wait_until(
            lambda: _job(catalog).state == JobState.DONE,
            timeout_s=180.0,
            message="the job to be done",
        )
        assert second.terminate() == 0
    finally:
        first.kill()
        second.kill()

    job = _job(catalog)
    key = label_key(LABELER_VERSION, VEHICLE, LOG_ID)
    assert (job.attempts, job.lease_owner) == (2, "w-second")
    assert job.error is not None
    assert "lease of w-killed expired on attempt 1" in job.error
    assert job.result is not None
    assert job.result["key"] == key
    # the shard and the drive state carried to the log's next segment, each written once
    end_state = end_state_key(LABELER_VERSION, VEHICLE, LOG_ID)
    assert sorted(store.list_keys("labels/")) == sorted([key, end_state])
    assert [r.object_key for r in catalog.list_labels()] == [key]
    counts = json.loads(second.output().strip().splitlines()[-1])
    assert (counts["done"], counts["failed"], counts["lost"]) == (1, 0, 0)
