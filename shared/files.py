"""Durable file replacement: the project's one way to write a file that must survive a crash.

The rule, for every variant: the content goes to a temporary file with a unique name in the
target's directory (``.<name>.<random>.tmp``), which is flushed and fsynced; ``os.replace``
puts it in place; then the directory is fsynced, so the rename itself survives a power cut. A
reader sees the old file or the new one, never a mix, and after a crash at any instant the
target holds one of the two. On any error the temporary file is removed and the target is
left as it was.

Concurrent writers of one target never share a temporary file (each name is unique and created
exclusively); the last ``os.replace`` wins and the file holds exactly one writer's content.

New files get the process's default permissions (``0o666`` less the umask) unless ``mode``
says otherwise (e.g. ``0o600`` for a private key, set before any byte is written).

Errors are ``OSError`` as the operating system raised it; callers convert it to their own
error type with the path in the message. ``fsync`` is a parameter so that tests can watch
which descriptors are made durable.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

Fsync = Callable[[int], None]
_TEMP = re.compile(r"\..+\.[0-9a-f]{16}\.tmp")


def temp_name(path: Path) -> Path:
    """A fresh temporary name beside ``path``: ``.<name>.<16 hex>.tmp`` (hidden, unique)."""
    return path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")


def sweep_temporaries(
    folder: Path | str, *, older_than_s: float, now: Callable[[], float] = time.time
) -> int:
    """Remove the temporary files of writes a crash cut short (names :func:`temp_name` makes)
    that were last modified more than ``older_than_s`` ago; how many. A younger one may be a
    write in progress in another process. A missing folder has none."""
    cutoff = now() - older_than_s
    removed = 0
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return 0
    for entry in entries:
        if not _TEMP.fullmatch(entry.name):
            continue
        with contextlib.suppress(FileNotFoundError):
            if entry.stat(follow_symlinks=False).st_mtime < cutoff:
                os.unlink(entry.path)
                removed += 1
    return removed


def fsync_dir(path: Path | str, *, fsync: Fsync = os.fsync) -> None:
    """Make the creations, renames and unlinks done in directory ``path`` durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_writer(
    path: Path | str, *, mode: int | None = None, fsync: Fsync = os.fsync
) -> Iterator[BinaryIO]:
    """A binary file that replaces ``path`` durably when the ``with`` block ends without error.

    The file's ``name`` is its temporary path, for a caller that must read back what it wrote
    before it is published (e.g. to hash it). An exception in the block removes the temporary
    file and leaves ``path`` untouched.
    """
    path = Path(path)
    tmp = temp_name(path)
    try:
        with open(tmp, "xb") as f:  # exclusive: never another writer's file
            if mode is not None:
                os.fchmod(f.fileno(), mode)
            yield f
            f.flush()
            fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent, fsync=fsync)


@contextlib.contextmanager
def atomic_path(path: Path | str, *, fsync: Fsync = os.fsync) -> Iterator[Path]:
    """A temporary path for a library that writes a file by name (``save_file(t, str(p))``);
    when the block ends without error the file there is fsynced and replaces ``path`` durably.

    The name ends in ``.tmp``: a writer that appends its own suffix (``numpy.savez``) should get
    a file object from :func:`atomic_writer` instead. An exception in the block, or a block that
    wrote nothing there, removes the temporary file and leaves ``path`` untouched.
    """
    path = Path(path)
    tmp = temp_name(path)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent, fsync=fsync)


def write_atomic(
    path: Path | str, data: bytes, *, mode: int | None = None, fsync: Fsync = os.fsync
) -> Path:
    """Replace ``path`` with ``data``, atomically and durably; returns ``path``."""
    path = Path(path)
    with atomic_writer(path, mode=mode, fsync=fsync) as f:
        f.write(data)
    return path


def write_text_atomic(
    path: Path | str,
    text: str,
    *,
    encoding: str = "utf-8",
    mode: int | None = None,
    fsync: Fsync = os.fsync,
) -> Path:
    """Replace ``path`` with ``text`` encoded, atomically and durably; returns ``path``."""
    return write_atomic(path, text.encode(encoding), mode=mode, fsync=fsync)
