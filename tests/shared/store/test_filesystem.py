"""File backend specifics: crash safety, leftovers, layout on disk."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import time
from pathlib import Path

import pytest

from shared.errors import InvalidInputError
from shared.store import (
    ChecksumMismatchError,
    CorruptObjectError,
    FileStore,
    InvalidKeyError,
    ObjectExistsError,
    ObjectNotFoundError,
    StoreUnavailableError,
)
from shared.store.info import SCHEMA_VERSION
from tests.shared.store.support import CONTEXT, crash_during_put, tree

HOUR = 3600.0


def age(path: Path, seconds: float = 2 * HOUR) -> None:
    """Backdate a file's times, as if it were left by a crash long ago."""
    then = time.time() - seconds
    os.utime(path, (then, then))


@pytest.fixture
def fs(tmp_path: Path) -> FileStore:
    store = FileStore(tmp_path / "store")
    store.check()
    return store


def test_a_leftover_temp_file_is_invisible_and_swept_once_old(fs: FileStore) -> None:
    fs.put_bytes("a/kept", b"kept")
    leftover = fs.root / "a" / ".crashed.0123456789abcdef.tmp"
    leftover_meta = fs.root / "a" / ".crashed.0123456789abcdef.mtmp"
    leftover.write_bytes(b"half of an object")
    leftover_meta.write_bytes(b'{"schema": 1, "ke')
    assert fs.head("a/crashed") is None
    assert list(fs.list_keys()) == ["a/kept"]
    assert fs.sweep(older_than_s=HOUR) == 0  # might be a write in progress: left alone
    assert leftover.exists()
    age(leftover)
    age(leftover_meta)
    assert fs.sweep(older_than_s=HOUR) == 2
    assert tree(fs.root) == ["a", "a/.kept.meta", "a/kept"]
    assert fs.get_bytes("a/kept") == b"kept"


@pytest.mark.parametrize("crash_at_link", [1, 2], ids=["before-content", "before-metadata"])
def test_a_writer_killed_mid_put_leaves_nothing_visible_and_a_retry_completes(
    fs: FileStore, crash_at_link: int
) -> None:
    data = b"log segment" * 1000
    child = CONTEXT.Process(
        target=crash_during_put, args=(fs.root, "logs/v/l.mcap", data, crash_at_link)
    )
    child.start()
    child.join(timeout=60)
    assert child.exitcode == 17  # it really died inside the put
    assert fs.head("logs/v/l.mcap") is None
    assert list(fs.list_keys()) == []
    with pytest.raises(ObjectNotFoundError):
        fs.get_bytes("logs/v/l.mcap")
    info = fs.put_bytes("logs/v/l.mcap", data)  # the retry after the crash
    assert fs.head("logs/v/l.mcap") == info
    assert fs.get_bytes("logs/v/l.mcap") == data
    for path in fs.root.rglob(".*tmp"):
        age(path)
    fs.sweep(older_than_s=HOUR)
    assert tree(fs.root) == ["logs", "logs/v", "logs/v/.l.mcap.meta", "logs/v/l.mcap"]


def test_content_left_without_metadata_keeps_its_key_against_different_content(
    fs: FileStore,
) -> None:
    # The state a crash between the two links leaves: complete content, no metadata.
    (fs.root / "k").mkdir()
    (fs.root / "k" / "obj").write_bytes(b"complete and verified")
    assert fs.head("k/obj") is None
    with pytest.raises(ObjectExistsError):
        fs.put_bytes("k/obj", b"something else")
    assert fs.get_bytes("k/obj") == b"complete and verified"  # repaired by the refused put


def test_sweep_recomputes_missing_metadata_of_old_content(fs: FileStore) -> None:
    (fs.root / "k").mkdir()
    content = fs.root / "k" / "obj"
    content.write_bytes(b"orphaned content")
    assert fs.sweep(older_than_s=HOUR) == 0
    age(content)
    assert fs.sweep(older_than_s=HOUR) == 1
    info = fs.head("k/obj")
    assert info is not None
    assert info.size == len(b"orphaned content")
    assert fs.get_bytes("k/obj") == b"orphaned content"


def test_metadata_left_by_a_crashed_delete_is_ignored_and_replaced(fs: FileStore) -> None:
    fs.put_bytes("k/obj", b"old content")
    (fs.root / "k" / "obj").unlink()  # delete removes the content first, then crashed
    assert fs.head("k/obj") is None
    assert list(fs.list_keys()) == []
    info = fs.put_bytes("k/obj", b"new content")
    assert fs.head("k/obj") == info
    assert fs.get_bytes("k/obj") == b"new content"


def test_old_orphan_metadata_is_swept(fs: FileStore) -> None:
    fs.put_bytes("k/obj", b"x")
    (fs.root / "k" / "obj").unlink()
    age(fs.root / "k" / ".obj.meta")
    assert fs.sweep(older_than_s=HOUR) == 1
    assert tree(fs.root) == []  # the empty directory went too


def test_published_objects_and_metadata_are_read_only_files(fs: FileStore) -> None:
    fs.put_bytes("r/o", b"immutable")
    for path in (fs.root / "r" / "o", fs.root / "r" / ".o.meta"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o444


def test_metadata_is_a_versioned_json_record_beside_the_content(fs: FileStore) -> None:
    info = fs.put_bytes("m/obj", b"abc", content_type="text/plain", metadata={"vehicle": "v1"})
    record = json.loads((fs.root / "m" / ".obj.meta").read_text())
    assert record["schema"] == SCHEMA_VERSION
    assert (record["key"], record["size"], record["sha256"]) == ("m/obj", 3, info.sha256)
    assert (record["content_type"], record["metadata"]) == ("text/plain", {"vehicle": "v1"})


def test_unreadable_metadata_is_reported_as_a_corrupt_object(fs: FileStore) -> None:
    fs.put_bytes("m/obj", b"abc")
    meta = fs.root / "m" / ".obj.meta"
    os.chmod(meta, 0o644)
    meta.write_text("{not json")
    with pytest.raises(CorruptObjectError, match="m/obj"):
        fs.head("m/obj")


def test_truncated_content_is_reported_as_a_corrupt_object(fs: FileStore) -> None:
    fs.put_bytes("m/obj", b"abcdef")
    content = fs.root / "m" / "obj"
    os.chmod(content, 0o644)
    content.write_bytes(b"abc")
    with pytest.raises(CorruptObjectError, match="6 bytes"):
        fs.get_bytes("m/obj")


def test_a_key_cannot_extend_another_objects_key(fs: FileStore) -> None:
    fs.put_bytes("a", b"object a")
    fs.put_bytes("x/y", b"object x/y")
    with pytest.raises(InvalidKeyError, match="a/b"):
        fs.put_bytes("a/b", b"under a")
    with pytest.raises(InvalidKeyError, match="x"):
        fs.put_bytes("x", b"over x/")
    assert sorted(fs.list_keys()) == ["a", "x/y"]


def test_copy_shares_the_content_by_hard_link(fs: FileStore) -> None:
    fs.put_bytes("c/src", b"shared")
    fs.copy("c/src", "c/dst")
    assert (fs.root / "c" / "src").stat().st_ino == (fs.root / "c" / "dst").stat().st_ino
    fs.delete("c/src")
    assert fs.get_bytes("c/dst") == b"shared"


def test_check_reports_an_unusable_root(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_bytes(b"")
    with pytest.raises(StoreUnavailableError, match="not a writable directory"):
        FileStore(blocker / "store").check()


def test_files_placed_by_hand_without_metadata_are_not_listed(fs: FileStore) -> None:
    (fs.root / "manual.bin").write_bytes(b"dropped here")
    (fs.root / ".hidden").write_bytes(b"ignored")
    assert list(fs.list_keys()) == []


def test_a_taken_file_becomes_the_object_by_hard_link_without_a_copy(
    fs: FileStore, tmp_path: Path
) -> None:
    source = tmp_path / "staged.bin"
    source.write_bytes(b"payload" * 1000)
    sha = hashlib.sha256(source.read_bytes()).hexdigest()
    info = fs.put_file("logs/a.mcap", source, sha256=sha, take=True)
    stored = fs.root / "logs" / "a.mcap"
    assert os.stat(stored).st_ino == os.stat(source).st_ino
    assert not os.stat(stored).st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    assert (info.sha256, info.size) == (sha, 7000)
    source.unlink()  # the caller drops its name: the object stays
    assert fs.get_bytes("logs/a.mcap") == b"payload" * 1000
    assert not [p for p in stored.parent.iterdir() if p.name.endswith(".tmp")]
    again = tmp_path / "again.bin"
    again.write_bytes(b"payload" * 1000)
    assert fs.put_file("logs/a.mcap", again, take=True).sha256 == sha  # idempotent
    again.write_bytes(b"other")
    with pytest.raises(ObjectExistsError):
        fs.put_file("logs/a.mcap", again, take=True)


def test_a_taken_file_with_the_wrong_checksum_stores_nothing(fs: FileStore, tmp_path: Path) -> None:
    source = tmp_path / "staged.bin"
    source.write_bytes(b"payload")
    with pytest.raises(ChecksumMismatchError):
        fs.put_file("logs/a.mcap", source, sha256="00" * 32, take=True)
    assert fs.head("logs/a.mcap") is None
    assert os.stat(source).st_nlink == 1  # no link left behind in the store
    assert list(fs.list_keys()) == []


def test_a_file_taken_with_a_verified_sha256_is_linked_without_being_read_again(
    fs: FileStore, tmp_path: Path
) -> None:
    source = tmp_path / "staged.bin"
    source.write_bytes(b"payload" * 1000)
    # The caller vouches for a hash; the store records it without reading the file (here the
    # claim is deliberately false, so only a store that did not re-hash records it).
    claimed = hashlib.sha256(b"the caller hashed something else").hexdigest()
    info = fs.put_file("logs/a.mcap", source, take=True, verified_sha256=claimed)
    stored = fs.root / "logs" / "a.mcap"
    assert os.stat(stored).st_ino == os.stat(source).st_ino
    assert not os.stat(stored).st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    assert (info.sha256, info.size) == (claimed, 7000)
    assert fs.head("logs/a.mcap") == info
    with pytest.raises(ChecksumMismatchError):  # reads still check the recorded hash
        fs.get_bytes("logs/a.mcap")


def test_a_verified_sha256_that_differs_from_the_expected_one_stores_nothing(
    fs: FileStore, tmp_path: Path
) -> None:
    source = tmp_path / "staged.bin"
    source.write_bytes(b"payload")
    sha = hashlib.sha256(b"payload").hexdigest()
    with pytest.raises(ChecksumMismatchError):
        fs.put_file("logs/a.mcap", source, sha256="00" * 32, take=True, verified_sha256=sha)
    assert fs.head("logs/a.mcap") is None
    assert os.stat(source).st_nlink == 1
    info = fs.put_file("logs/a.mcap", source, sha256=sha, take=True, verified_sha256=sha)
    assert info.sha256 == sha
    assert fs.get_bytes("logs/a.mcap") == b"payload"


def test_a_verified_sha256_is_refused_for_a_file_the_caller_keeps(
    fs: FileStore, tmp_path: Path
) -> None:
    source = tmp_path / "kept.bin"
    source.write_bytes(b"payload")
    sha = hashlib.sha256(b"payload").hexdigest()
    with pytest.raises(InvalidInputError, match="take=True"):
        fs.put_file("logs/a.mcap", source, verified_sha256=sha)
    assert fs.head("logs/a.mcap") is None
