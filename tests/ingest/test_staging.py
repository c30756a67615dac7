"""Staging: chunks written in place with a journal, duplicates, conflicts, crashes, sweeping."""

from __future__ import annotations

import hashlib
import os
import threading
import time
from pathlib import Path

import pytest

from ingest.errors import ConflictError, StagingBusyError
from ingest.staging import JOURNAL, Staging
from shared.errors import InvalidInputError
from shared.store import FileStore

SHA = "ab" * 32
UP = ("car-a", "log-1", SHA)


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def put(staging: Staging, index: int, data: bytes, chunk_size: int = 10) -> bool:
    return staging.write_chunk(*UP, index, data, sha(data), chunk_size=chunk_size)


def test_chunks_land_at_their_offsets_so_the_data_file_is_the_log(tmp_path: Path) -> None:
    staging = Staging(tmp_path)
    for index in (2, 0, 1):
        assert put(staging, index, bytes([index]) * (10 if index < 2 else 4))
    assert not put(staging, 0, b"\x00" * 10)
    assert staging.held(*UP, 10) == [0, 1, 2]
    sealed = staging.seal(*UP)
    expected = b"\x00" * 10 + b"\x01" * 10 + b"\x02" * 4
    assert sealed.path == staging.data_path(*UP)
    assert sealed.path.read_bytes() == expected
    assert sealed.size == 24
    assert sorted(p.name for p in staging.upload_dir(*UP).iterdir()) == ["data", "journal"]


def test_a_different_chunk_at_a_held_index_is_refused(tmp_path: Path) -> None:
    staging = Staging(tmp_path)
    put(staging, 0, b"one")
    with pytest.raises(FileExistsError):
        put(staging, 0, b"two")
    assert staging.data_path(*UP).read_bytes() == b"one"


def restart(staging: Staging) -> Staging:
    """The same directory in a new process: the old one's state is gone, its lock released."""
    staging.close()
    return Staging(staging.root)


def test_held_chunks_survive_a_restart_and_another_chunk_size_holds_nothing(
    tmp_path: Path,
) -> None:
    staging = Staging(tmp_path)
    put(staging, 1, b"y" * 10)
    restarted = restart(staging)
    assert restarted.held(*UP, 10) == [1]
    assert restarted.held(*UP, 7) == []
    with pytest.raises(FileExistsError):
        put(restarted, 1, b"z" * 10)


def test_a_journal_record_torn_by_a_crash_is_cut_off_and_the_chunk_is_sent_again(
    tmp_path: Path,
) -> None:
    staging = Staging(tmp_path)
    put(staging, 0, b"a" * 10)
    put(staging, 1, b"b" * 10)
    journal = staging.upload_dir(*UP) / JOURNAL
    journal.write_bytes(journal.read_bytes()[:-5])  # the crash tore the second record
    restarted = restart(staging)
    assert restarted.held(*UP, 10) == [0]
    assert put(restarted, 1, b"b" * 10)  # resent, appended after the cut
    assert restart(restarted).held(*UP, 10) == [0, 1]


def test_bytes_written_without_their_record_are_not_held_and_may_be_replaced(
    tmp_path: Path,
) -> None:
    staging = Staging(tmp_path)
    put(staging, 0, b"a" * 10)
    with staging.data_path(*UP).open("r+b") as f:  # a crash after the data, before the record
        f.seek(10)
        f.write(b"junk")
    restarted = restart(staging)
    assert restarted.held(*UP, 10) == [0]
    assert put(restarted, 1, b"b" * 10)
    assert staging.data_path(*UP).read_bytes() == b"a" * 10 + b"b" * 10


def test_a_sealed_or_stored_upload_takes_no_new_chunk(tmp_path: Path) -> None:
    staging = Staging(tmp_path / "staging")
    put(staging, 0, b"a" * 10)
    sealed = staging.seal(*UP)
    with pytest.raises(FileExistsError, match="committed"):
        put(staging, 1, b"b" * 10)
    assert not put(staging, 0, b"a" * 10)  # a duplicate is still answered
    staging.unseal(*UP)
    FileStore(tmp_path / "store").put_file("logs/x.mcap", sealed.path, take=True)
    with pytest.raises(FileExistsError, match="stored"):
        put(staging, 1, b"b" * 10)
    with pytest.raises(FileExistsError, match="stored"):
        put(restart(staging), 1, b"b" * 10)
    assert FileStore(tmp_path / "store").get_bytes("logs/x.mcap") == b"a" * 10


@pytest.mark.parametrize(("vehicle", "log"), [("..", "x"), ("car-a", "../x"), ("car-a", ".x")])
def test_ids_that_could_leave_the_staging_directory_are_refused(
    tmp_path: Path, vehicle: str, log: str
) -> None:
    with pytest.raises(InvalidInputError):
        Staging(tmp_path / "staging").upload_dir(vehicle, log, SHA)


def test_sweeps_remove_crash_leftovers_and_abandoned_uploads_only(tmp_path: Path) -> None:
    staging = Staging(tmp_path)
    staging.write_chunk("car-a", "old", SHA, 0, b"x", sha(b"x"), chunk_size=1)
    staging.write_chunk("car-a", "new", SHA, 0, b"y", sha(b"y"), chunk_size=1)
    leftover = staging.upload_dir("car-a", "new", SHA) / ".3.abc.tmp"
    leftover.write_bytes(b"partial")
    assert staging.sweep_temporary() == 1
    assert not leftover.exists()
    old = staging.upload_dir("car-a", "old", SHA)
    week_ago = time.time() - 8 * 86400
    for path in (*old.iterdir(), old):
        os.utime(path, (week_ago, week_ago))
    assert staging.sweep_abandoned(7 * 86400) == 1
    assert not old.exists()
    assert staging.held("car-a", "new", SHA, 1) == [0]


def test_a_second_process_on_the_same_directory_is_refused(tmp_path: Path) -> None:
    staging = Staging(tmp_path)
    with pytest.raises(StagingBusyError, match="in use"):
        Staging(tmp_path)
    staging.close()
    Staging(tmp_path).close()


def test_a_chunk_claiming_another_log_size_than_its_upload_is_refused(tmp_path: Path) -> None:
    staging = Staging(tmp_path)
    staging.write_chunk(*UP, 0, b"a" * 10, sha(b"a" * 10), chunk_size=10, log_size=20)
    with pytest.raises(ConflictError, match="log_size 20, not 4096"):
        staging.write_chunk(*UP, 1, b"b" * 10, sha(b"b" * 10), chunk_size=10, log_size=4096)
    assert restart(staging).held(*UP, 10) == [0]


def test_a_sweep_leaves_an_upload_with_a_chunk_in_flight_alone(tmp_path: Path) -> None:
    gate, flushing = threading.Event(), threading.Event()

    def fsync(fd: int) -> None:
        flushing.set()
        assert gate.wait(10)
        os.fdatasync(fd)

    staging = Staging(tmp_path, fsync=fsync)
    writer = threading.Thread(target=put, args=(staging, 0, b"a" * 10))
    writer.start()
    assert flushing.wait(10)  # the chunk is written and waits for its flush
    age(staging.upload_dir(*UP), 2 * 86400)
    assert staging.sweep_abandoned(86400) == 0
    gate.set()
    writer.join(10)
    assert staging.held(*UP, 10) == [0]
    age(staging.upload_dir(*UP), 2 * 86400)
    assert staging.sweep_abandoned(86400) == 1
    assert staging.held(*UP, 10) == []
    assert put(staging, 0, b"a" * 10)  # a chunk after the sweep starts the upload again


def test_an_upload_a_crash_left_half_swept_is_removed_at_start(tmp_path: Path) -> None:
    staging = Staging(tmp_path)
    put(staging, 0, b"a" * 10)
    directory = staging.upload_dir(*UP)
    tomb = directory.with_name(f".{directory.name}.swept")
    directory.rename(tomb)  # where a sweep puts it before deleting it
    assert restart(staging).sweep_temporary() == 1
    assert not tomb.exists()


def age(directory: Path, seconds: float) -> None:
    then = time.time() - seconds
    for path in (*directory.iterdir(), directory):
        os.utime(path, (then, then))
