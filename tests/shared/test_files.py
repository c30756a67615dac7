"""Durable file replacement (shared.files): content, failures, concurrency, what is fsynced."""

from __future__ import annotations

import os
import stat
import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from shared.files import (
    atomic_path,
    atomic_writer,
    fsync_dir,
    sweep_temporaries,
    temp_name,
    write_atomic,
    write_text_atomic,
)


class SyncLog:
    """An fsync that really syncs and records what kind of file each descriptor was."""

    def __init__(self) -> None:
        self.kinds: list[str] = []
        self.inodes: list[int] = []

    def __call__(self, fd: int) -> None:
        st = os.fstat(fd)
        self.kinds.append("dir" if stat.S_ISDIR(st.st_mode) else "file")
        self.inodes.append(st.st_ino)
        os.fsync(fd)


class WriterFailedError(Exception):
    pass


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_write_atomic_creates_then_replaces_the_content(tmp_path: Path) -> None:
    target = tmp_path / "state.json"
    assert write_atomic(target, b"one") == target
    assert target.read_bytes() == b"one"
    write_atomic(target, b"two, longer")
    assert target.read_bytes() == b"two, longer"
    assert leftovers(tmp_path) == []


def test_write_text_atomic_encodes_the_text(tmp_path: Path) -> None:
    target = tmp_path / "report.md"
    write_text_atomic(target, "Größe: 5 m\n")
    assert target.read_text(encoding="utf-8") == "Größe: 5 m\n"


def test_the_file_and_then_its_directory_are_fsynced(tmp_path: Path) -> None:
    target = tmp_path / "key"
    sync = SyncLog()
    write_atomic(target, b"secret", fsync=sync)
    assert sync.kinds == ["file", "dir"]
    assert sync.inodes == [target.stat().st_ino, tmp_path.stat().st_ino]


def test_a_streamed_write_and_a_write_by_name_fsync_file_and_directory(tmp_path: Path) -> None:
    streamed, sync = tmp_path / "a.bin", SyncLog()
    with atomic_writer(streamed, fsync=sync) as f:
        f.write(b"x" * 3)
        f.write(b"y")
    assert streamed.read_bytes() == b"xxxy"
    assert sync.kinds == ["file", "dir"]
    by_name, sync = tmp_path / "b.bin", SyncLog()
    with atomic_path(by_name, fsync=sync) as tmp:
        tmp.write_bytes(b"written by a library")
    assert by_name.read_bytes() == b"written by a library"
    assert sync.kinds == ["file", "dir"]
    assert sync.inodes == [by_name.stat().st_ino, tmp_path.stat().st_ino]


def test_fsync_dir_syncs_the_directory_itself(tmp_path: Path) -> None:
    sync = SyncLog()
    fsync_dir(tmp_path, fsync=sync)
    assert sync.kinds == ["dir"]
    assert sync.inodes == [tmp_path.stat().st_ino]


def write_half_streamed(target: Path) -> None:
    with atomic_writer(target) as f:
        f.write(b"half of the new")
        raise WriterFailedError


def write_half_by_name(target: Path) -> None:
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise WriterFailedError


@pytest.mark.parametrize("write_half", [write_half_streamed, write_half_by_name])
def test_a_write_failing_midway_keeps_the_old_file_and_leaves_no_temp(
    tmp_path: Path, write_half: Callable[[Path], None]
) -> None:
    target = tmp_path / "weights.safetensors"
    target.write_bytes(b"old")
    with pytest.raises(WriterFailedError):
        write_half(target)
    assert target.read_bytes() == b"old"
    assert leftovers(tmp_path) == []


def test_a_write_by_name_that_wrote_nothing_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "table.tum"
    target.write_bytes(b"old")
    with pytest.raises(FileNotFoundError), atomic_path(target):
        pass  # nothing was written there: nothing replaces the old file
    assert target.read_bytes() == b"old"
    assert leftovers(tmp_path) == []


def test_a_failing_fsync_keeps_the_old_file_and_leaves_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "state.json"
    target.write_bytes(b"old")

    def broken(fd: int) -> None:
        raise OSError(5, "Input/output error")

    with pytest.raises(OSError, match="Input/output"):
        write_atomic(target, b"new", fsync=broken)
    assert target.read_bytes() == b"old"
    assert leftovers(tmp_path) == []


def test_a_missing_directory_raises_and_creates_nothing(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        write_atomic(tmp_path / "absent" / "f", b"x")
    assert list(tmp_path.iterdir()) == []


def test_mode_sets_the_permissions_before_the_content(tmp_path: Path) -> None:
    target = tmp_path / "private.pem"
    with atomic_writer(target, mode=0o600) as f:
        assert stat.S_IMODE(os.fstat(f.fileno()).st_mode) == 0o600
        f.write(b"key")
    assert stat.S_IMODE(target.stat().st_mode) == 0o600


def test_the_streamed_file_is_named_by_its_temporary_path(tmp_path: Path) -> None:
    target = tmp_path / "log.mcap"
    with atomic_writer(target) as f:
        f.write(b"abc")
        f.flush()
        tmp = Path(f.name)
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".log.mcap.")
        assert tmp.read_bytes() == b"abc"
    assert not tmp.exists()


def test_temporary_names_are_hidden_unique_and_end_in_tmp(tmp_path: Path) -> None:
    names = {temp_name(tmp_path / "x.json").name for _ in range(100)}
    assert len(names) == 100
    assert all(n.startswith(".x.json.") and n.endswith(".tmp") for n in names)


def test_concurrent_writers_each_use_their_own_temp_and_one_whole_content_wins(
    tmp_path: Path,
) -> None:
    target = tmp_path / "current"
    contents = [bytes([65 + i]) * 200_000 for i in range(8)]
    inside = threading.Barrier(len(contents))
    temps: list[str] = []

    def writer(data: bytes) -> None:
        with atomic_writer(target) as f:
            temps.append(f.name)
            inside.wait(10)  # every writer holds its temporary file open at once
            f.write(data)

    threads = [threading.Thread(target=writer, args=(c,)) for c in contents]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert len(set(temps)) == len(contents)
    assert target.read_bytes() in contents
    assert leftovers(tmp_path) == []


def test_sweep_removes_only_old_temporaries_of_cut_writes(tmp_path: Path) -> None:
    old, young = temp_name(tmp_path / "a.mcap"), temp_name(tmp_path / "b.json")
    others = [tmp_path / "a.mcap", tmp_path / ".a.mcap.meta", tmp_path / ".x.tmp"]
    for path in (old, young, *others):
        path.write_bytes(b"x")
    os.utime(old, (1000.0, 1000.0))
    os.utime(young, (1900.0, 1900.0))
    assert sweep_temporaries(tmp_path, older_than_s=600, now=lambda: 2000.0) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in (young, *others))
    assert sweep_temporaries(tmp_path / "absent", older_than_s=0) == 0
