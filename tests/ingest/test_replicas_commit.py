"""Two IngestService replicas (``ingest.staging_store``) on one file store and one catalog racing
the commit of one upload: one log, one job, and the loser answers from the catalog.

The race is forced at the exact point: the losing replica's staging is a :class:`StoreStaging`
that lets the other replica run its whole real commit just before it reads the chunks (after its
own ``held`` check), or between listing the chunks and reading them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from hashlib import sha256
from pathlib import Path

import pytest

from ingest.service import IngestService
from ingest.staging import Sealed
from ingest.store_staging import Span, StoreStaging
from shared.catalog import Catalog, open_catalog
from shared.protocol import CommitReply, CommitRequest, UploadRef, generate_keypair
from shared.store import ObjectStore, log_key, open_store, quarantine_key
from shared.transport import ingest_commit_key, parse_ingest_key
from tests.ingest.client import read_chunks, upload_ref
from tests.ingest.conftest import ingest_settings
from tests.ingest.logs import write_drive_log

CHUNK = 16 * 1024


class OtherCommitsFirst(StoreStaging):
    """A replica's staging at which another replica's commit runs ``when`` it reads chunks."""

    def __init__(self, base: StoreStaging, other: Callable[[], object], when: str) -> None:
        base.close()
        super().__init__(base.store, base.root, base.limits)
        self.other, self.when = other, when
        self.sealing = False

    def seal(self, vehicle: str, log: str, log_sha256: str) -> Sealed:
        self.sealing = True
        if self.when == "before listing":
            self.other()
        return super().seal(vehicle, log, log_sha256)

    def _spans(self, vehicle: str, log: str, log_sha256: str) -> list[Span]:
        spans = super()._spans(vehicle, log, log_sha256)
        if self.when == "after listing" and self.sealing:  # not held()'s listing
            self.when = "done"
            self.other()
        return spans


@pytest.fixture
def replicas(tmp_path: Path) -> Iterator[tuple[IngestService, IngestService]]:
    opened: list[Catalog | ObjectStore] = []
    services = []
    for name in ("a", "b"):
        settings = ingest_settings(tmp_path, staging_store=True)
        settings.ingest.staging_dir = tmp_path / f"staging-{name}"
        settings.data_dir = tmp_path / f"data-{name}"
        catalog = open_catalog(settings.catalog)
        store = open_store(settings.store)
        opened += [catalog, store]
        services.append(IngestService(settings, store, catalog))
    services[0].catalog.add_vehicle("car-a", generate_keypair()[1])
    try:
        yield services[0], services[1]
    finally:
        for service in services:
            service.close()
        for thing in opened:
            thing.close()


def staged(service: IngestService, tmp_path: Path, imu_hz: float = 100.0) -> UploadRef:
    log = write_drive_log(tmp_path / "drive.mcap", seconds=3, imu_hz=imu_hz)
    ref = upload_ref(log, CHUNK)
    for index, data in read_chunks(log, CHUNK):
        service.staging.write_chunk(
            "car-a", "drive-1", ref.log_sha256, index, data, sha256(data).hexdigest(),
            chunk_size=CHUNK, log_size=ref.log_size,
        )  # fmt: skip
    return ref


def commit(service: IngestService, ref: UploadRef) -> CommitReply:
    key = ingest_commit_key("car-a", "drive-1")
    return service.commit(parse_ingest_key(key), CommitRequest(ref, ref.n_chunks), key)


def assert_one_log(service: IngestService, ref: UploadRef) -> None:
    assert [(r.log_id, r.sha256) for r in service.catalog.list_logs()] == [
        ("drive-1", ref.log_sha256)
    ]
    assert len(service.catalog.list_jobs()) == 1
    info = service.store.head(log_key("car-a", "drive-1"))
    assert info is not None
    assert info.sha256 == ref.log_sha256
    assert list(service.store.list_keys("staging/")) == []


def test_the_replica_a_commit_reaches_second_answers_duplicate(
    replicas: tuple[IngestService, IngestService], tmp_path: Path
) -> None:
    a, b = replicas
    ref = staged(a, tmp_path)
    first, second = commit(a, ref), commit(b, ref)
    assert (first.state, first.duplicate) == ("committed", False)
    assert (second.state, second.duplicate) == ("committed", True)
    assert_one_log(a, ref)


@pytest.mark.parametrize("when", ["before listing", "after listing"])
def test_a_commit_whose_chunks_another_replica_committed_and_dropped_answers_from_the_catalog(
    replicas: tuple[IngestService, IngestService], tmp_path: Path, when: str
) -> None:
    a, b = replicas
    ref = staged(b, tmp_path)
    won: list[CommitReply] = []
    assert isinstance(b.staging, StoreStaging)
    racing = OtherCommitsFirst(b.staging, lambda: won.append(commit(a, ref)), when)
    b.staging = racing
    reply = commit(b, ref)
    assert [(w.state, w.duplicate) for w in won] == [("committed", False)]
    assert (reply.state, reply.duplicate) == ("committed", True)
    assert_one_log(b, ref)
    assert list(racing.scratch.iterdir()) == []


def test_a_log_failing_validation_is_quarantined_once_through_either_replica(
    replicas: tuple[IngestService, IngestService], tmp_path: Path
) -> None:
    a, b = replicas
    ref = staged(b, tmp_path, imu_hz=20.0)  # under ingest.validation.min_imu_hz
    first, second = commit(a, ref), commit(b, ref)
    assert (first.state, first.duplicate) == ("quarantined", False)
    assert (second.state, second.duplicate) == ("quarantined", True)
    assert any("imu" in reason for reason in first.reasons)
    (record,) = a.catalog.list_logs()
    assert record.object_key == quarantine_key("car-a", "drive-1")
    assert a.catalog.list_jobs() == []
    assert a.store.head(quarantine_key("car-a", "drive-1")) is not None
    assert a.store.head(log_key("car-a", "drive-1")) is None
    assert list(a.store.list_keys("staging/")) == []
