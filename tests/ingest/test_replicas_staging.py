"""StoreStaging: uploads in progress in the object store, shared by ingest replicas.

Two :class:`StoreStaging` instances on one store stand for two replicas (each its own local
directory), on a real file store and a real S3 endpoint (moto over HTTP).
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from ingest.errors import ConflictError, StagedUploadGoneError, StagingBusyError, StagingQuotaError
from ingest.quota import QuotaLimits
from ingest.store_staging import StoreStaging, gap_free, parse_chunk_name
from shared.config import StoreSettings
from shared.store import (
    FileStore,
    ObjectStore,
    open_store,
    staged_chunk_key,
    staged_claim_key,
)

CHUNK = 4096
GiB = 1 << 30
LIMITS = QuotaLimits(
    vehicle_uploads=4, vehicle_bytes=8 * GiB, total_bytes=64 * GiB, min_free_bytes=0
)


@pytest.fixture(params=["file", "s3"])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[ObjectStore]:
    if request.param == "file":
        yield FileStore(tmp_path / "store")
        return
    make: Callable[..., StoreSettings] = request.getfixturevalue("s3_settings")
    with open_store(make()) as s3:
        s3.check()
        yield s3


def replica(store: ObjectStore, root: Path, limits: QuotaLimits = LIMITS) -> StoreStaging:
    return StoreStaging(store, root, limits)


def log_bytes(size: int = 3 * CHUNK + 100) -> bytes:
    return bytes((i * 7 + i // 251) % 256 for i in range(size))


def chunks_of(data: bytes) -> list[tuple[int, bytes, str]]:
    return [
        (i, data[o : o + CHUNK], hashlib.sha256(data[o : o + CHUNK]).hexdigest())
        for i, o in enumerate(range(0, len(data), CHUNK))
    ]


def write(staging: StoreStaging, data: bytes, index: int, log: str = "drive-1") -> bool:
    i, chunk, digest = chunks_of(data)[index]
    sha = hashlib.sha256(data).hexdigest()
    return staging.write_chunk(
        "car-a", log, sha, i, chunk, digest, chunk_size=CHUNK, log_size=len(data)
    )


def test_a_chunk_stored_by_one_replica_is_held_by_the_other_and_a_second_write_is_a_no_op(
    store: ObjectStore, tmp_path: Path
) -> None:
    a, b = replica(store, tmp_path / "a"), replica(store, tmp_path / "b")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    assert write(a, data, 0)
    assert b.held("car-a", "drive-1", sha, CHUNK) == [0]
    assert not write(b, data, 0)  # the same chunk again, through the other replica
    assert not write(a, data, 0)
    assert write(b, data, 2)
    assert a.held("car-a", "drive-1", sha, CHUNK) == [0, 2]


def test_another_chunk_for_a_held_range_is_refused_on_every_replica(
    store: ObjectStore, tmp_path: Path
) -> None:
    a, b = replica(store, tmp_path / "a"), replica(store, tmp_path / "b")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    assert write(a, data, 1)
    other = bytes(CHUNK)
    for staging in (a, b):
        with pytest.raises(FileExistsError, match="holds another chunk"):
            staging.write_chunk(
                "car-a", "drive-1", sha, 1, other, hashlib.sha256(other).hexdigest(),
                chunk_size=CHUNK, log_size=len(data),
            )  # fmt: skip


def test_a_chunk_claiming_another_log_size_than_the_upload_is_a_conflict(
    store: ObjectStore, tmp_path: Path
) -> None:
    a, b = replica(store, tmp_path / "a"), replica(store, tmp_path / "b")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    assert write(a, data, 0)
    _, chunk, digest = chunks_of(data)[1]
    for staging in (b, a):  # b reads the claim from the store, a remembers it
        with pytest.raises(ConflictError, match=f"log_size {len(data)}, not {len(data) + 1}"):
            staging.write_chunk(
                "car-a", "drive-1", sha, 1, chunk, digest, chunk_size=CHUNK,
                log_size=len(data) + 1,
            )  # fmt: skip
    assert a.held("car-a", "drive-1", sha, CHUNK) == [0]


def test_the_other_replica_assembles_the_log_and_its_sha256_from_the_stored_chunks(
    store: ObjectStore, tmp_path: Path
) -> None:
    a, b = replica(store, tmp_path / "a"), replica(store, tmp_path / "b")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    for index in range(len(chunks_of(data))):
        assert write(a if index % 2 else b, data, index)
    sealed = b.seal("car-a", "drive-1", sha)
    assert sealed.size == len(data)
    assert sealed.path.read_bytes() == data
    assert b.log_sha256("car-a", "drive-1", sha, len(data)) == sha
    assert b.log_sha256("car-a", "drive-1", sha, 10) == hashlib.sha256(data[:10]).hexdigest()
    b.unseal("car-a", "drive-1", sha)
    assert not sealed.path.exists()
    assert b.log_sha256("car-a", "drive-1", sha, len(data)) is None


def test_a_gap_stops_the_assembly_so_the_size_check_refuses_it(
    store: ObjectStore, tmp_path: Path
) -> None:
    a = replica(store, tmp_path / "a")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    assert write(a, data, 0)
    assert write(a, data, 2)
    sealed = a.seal("car-a", "drive-1", sha)
    assert sealed.size == CHUNK  # only the run from offset 0


def test_a_chunk_corrupt_in_the_store_is_dropped_not_assembled(tmp_path: Path) -> None:
    store = FileStore(tmp_path / "store")
    a = replica(store, tmp_path / "a")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    for index in range(len(chunks_of(data))):
        write(a, data, index)
    path = store.root / staged_chunk_key("car-a", "drive-1", sha, CHUNK, CHUNK)
    os.chmod(path, stat.S_IRUSR | stat.S_IWUSR)
    path.write_bytes(bytes(CHUNK))  # the object no longer holds what it recorded
    with pytest.raises(StagedUploadGoneError, match="corrupt in the store and is dropped"):
        a.seal("car-a", "drive-1", sha)
    assert list(a.scratch.iterdir()) == []
    assert a.held("car-a", "drive-1", sha, CHUNK) == [0, 2, 3]  # index 1 is sent again
    assert write(a, data, 1)
    assert a.seal("car-a", "drive-1", sha).path.read_bytes() == data


def test_a_chunk_gone_under_the_commit_is_gone_not_assembled(tmp_path: Path) -> None:
    store = FileStore(tmp_path / "store")
    a = replica(store, tmp_path / "a")
    data = log_bytes(20 * CHUNK)  # more chunks than are read at once
    sha = hashlib.sha256(data).hexdigest()
    for index in range(len(chunks_of(data))):
        write(a, data, index)
    store.delete(staged_chunk_key("car-a", "drive-1", sha, 15 * CHUNK, CHUNK))
    assert a.seal("car-a", "drive-1", sha).size == 15 * CHUNK  # the run up to the gap
    listed = a._spans("car-a", "drive-1", sha)
    store.delete(staged_chunk_key("car-a", "drive-1", sha, 3 * CHUNK, CHUNK))
    with pytest.raises(StagedUploadGoneError, match="vanished during the commit"):
        list(a._read_in_order([staged_chunk_key("car-a", "drive-1", sha, *s) for s in listed]))


def test_remove_upload_by_one_replica_leaves_nothing_for_the_other_and_is_idempotent(
    store: ObjectStore, tmp_path: Path
) -> None:
    a, b = replica(store, tmp_path / "a"), replica(store, tmp_path / "b")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    write(a, data, 0)
    write(a, data, 1)
    a.remove_upload("car-a", "drive-1", sha)
    b.remove_upload("car-a", "drive-1", sha)
    assert b.held("car-a", "drive-1", sha, CHUNK) == []
    assert list(store.list_keys("staging/")) == []


def test_a_vehicle_over_its_open_uploads_is_refused_counting_those_opened_on_another_replica(
    store: ObjectStore, tmp_path: Path
) -> None:
    one = QuotaLimits(
        vehicle_uploads=1, vehicle_bytes=8 * GiB, total_bytes=64 * GiB, min_free_bytes=0
    )
    a, b = replica(store, tmp_path / "a", one), replica(store, tmp_path / "b", one)
    data = log_bytes()
    assert write(a, data, 0, log="drive-1")
    assert write(b, data, 1, log="drive-1")  # the same upload: already admitted
    with pytest.raises(StagingQuotaError, match="max_uploads_per_vehicle"):
        write(b, data, 0, log="drive-2")


def test_sweep_drops_uploads_idle_past_the_bound_and_leaves_fresh_ones(
    store: ObjectStore, tmp_path: Path
) -> None:
    a, b = replica(store, tmp_path / "a"), replica(store, tmp_path / "b")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    write(a, data, 0)
    assert b.sweep_abandoned(3600.0) == 0
    assert a.held("car-a", "drive-1", sha, CHUNK) == [0]
    assert b.sweep_abandoned(3600.0, now=4e9) == 1
    assert a.held("car-a", "drive-1", sha, CHUNK) == []
    assert list(store.list_keys("staging/")) == []


def test_sweep_also_drops_chunks_left_without_a_claim(store: ObjectStore, tmp_path: Path) -> None:
    a = replica(store, tmp_path / "a")
    data = log_bytes()
    sha = hashlib.sha256(data).hexdigest()
    write(a, data, 0)
    store.delete(staged_claim_key("car-a", "drive-1", sha))  # as a late write after a commit
    store.put_bytes("staging/car-a/drive-1/kept.bin", b"not an upload's")
    assert a.sweep_abandoned(3600.0, now=4e9) == 1
    assert list(store.list_keys("staging/")) == ["staging/car-a/drive-1/kept.bin"]


def test_each_replica_holds_its_own_directory_and_clears_its_scratch_at_start(
    tmp_path: Path,
) -> None:
    store = FileStore(tmp_path / "store")
    a = replica(store, tmp_path / "a")
    with pytest.raises(StagingBusyError, match="in use by another ingest process"):
        replica(store, tmp_path / "a")
    (a.scratch / "left.log").write_bytes(b"x")
    assert a.sweep_temporary() == 1
    assert list(a.scratch.iterdir()) == []
    a.close()
    replica(store, tmp_path / "a").close()  # released


def test_chunk_names_parse_back_and_the_cover_runs_from_zero() -> None:
    key = staged_chunk_key("car-a", "drive-1", "a" * 64, 8192, 4096)
    assert parse_chunk_name(key.rsplit("/", 1)[1]) == (8192, 4096)
    assert parse_chunk_name("claim.json") is None
    assert parse_chunk_name("x-1.chunk") is None
    assert gap_free([(4096, 4096), (0, 4096), (16384, 1)]) == [(0, 4096), (4096, 4096)]
    assert gap_free([(1, 5)]) == []
