"""The sha256 of an upload's contiguous prefix, kept up to date while chunks arrive.

Chunks arrive out of order and are written in place in the upload's data file. A
:class:`PrefixHash` is told of each chunk once it is durable (:meth:`PrefixHash.add`) and
:meth:`PrefixHash.advance` hashes forward from the end of the prefix hashed so far, through
every durable chunk that follows it without a gap: a chunk that arrived ahead of a gap waits
until the gap fills. A chunk's bytes are hashed from memory when they were handed over (at
most :data:`MAX_HELD` per upload are kept), else read back from the data file (the page cache,
just written) into one reused buffer. After a restart the durable chunks of the journal are
added without bytes and the prefix is recomputed from the file.

At commit, :meth:`PrefixHash.hexdigest` hashes whatever tail is left in the caller's thread,
so the commit no longer reads the whole log to learn its sha256.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Final

#: Chunks ahead of the hashed prefix whose bytes are kept in memory (per upload).
MAX_HELD: Final = 8
#: Bytes read from a file and hashed at a time (one reused buffer).
BLOCK: Final = 1 << 20

Span = tuple[int, int]


def _update_from_file(sha: Any, fd: int, offset: int, length: int, buffer: bytearray) -> None:
    """Hash ``length`` bytes of ``fd`` at ``offset`` (OSError when the file is shorter).

    Read a block at a time into ``buffer``, reused: measured here, a 1 MiB buffer that stays in
    the CPU cache costs less CPU than a fresh buffer per block (page faults) or hashing the
    mapped file (faults again), and less than larger blocks (which leave the cache).
    """
    view = memoryview(buffer)
    end = offset + length
    while offset < end:
        got = os.preadv(fd, [view[: min(len(buffer), end - offset)]], offset)
        if got == 0:
            raise OSError(f"file descriptor {fd}: shorter than {end} bytes to hash")
        sha.update(view[:got])
        offset += got


def hash_file(path: Path, size: int) -> str:
    """The hex sha256 of the first ``size`` bytes of ``path`` (OSError when it is shorter)."""
    sha = hashlib.sha256()
    fd = os.open(path, os.O_RDONLY)
    try:
        _update_from_file(sha, fd, 0, size, bytearray(BLOCK))
    except OSError as err:
        raise OSError(f"{path}: {err}") from err
    finally:
        os.close(fd)
    return sha.hexdigest()


class PrefixHash:
    """Running sha256 of the gap-free start of one data file; safe to share between threads."""

    def __init__(self, path: Path, spans: Iterable[Span] = ()) -> None:
        """Hash ``path``'s prefix; ``spans`` (offset, length) are durable chunks already there."""
        self.path = Path(path)
        self._sha = hashlib.sha256()
        self._hashed = 0  # bytes [0, _hashed) are in _sha; only changed under _hashing
        self._claimed = 0  # ... and [_hashed, _claimed) are being hashed now
        self._ahead: dict[int, tuple[int, bytes | None]] = {}
        self._held = 0
        self._lock = threading.Lock()  # guards _ahead and _held (short holds)
        self._hashing = threading.Lock()  # one thread hashes at a time
        for offset, length in spans:
            self._ahead[offset] = (length, None)

    @property
    def hashed(self) -> int:
        """Bytes hashed so far (the prefix ``[0, hashed)``)."""
        return self._hashed

    def add(self, offset: int, length: int, data: bytes | None = None) -> bool:
        """Note a durable chunk at ``offset``; True when the prefix can grow now.

        ``data`` (the chunk's bytes, not copied) saves reading it back from the file.
        """
        with self._lock:
            if offset < self._claimed or offset in self._ahead:
                return False
            if data is not None and self._held >= MAX_HELD and offset != self._hashed:
                data = None  # bounded memory: read it back from the file when its turn comes
            if data is not None:
                self._held += 1
            self._ahead[offset] = (length, data)
            return offset == self._claimed

    def _next(self) -> tuple[int, bytes | None] | None:
        with self._lock:
            item = self._ahead.pop(self._hashed, None)
            if item is not None:
                self._claimed = self._hashed + item[0]
                if item[1] is not None:
                    self._held -= 1
            return item

    def _unclaim(self, length: int) -> None:
        with self._lock:
            self._ahead[self._hashed] = (length, None)
            self._claimed = self._hashed

    def advance(self) -> int:
        """Hash every chunk that continues the prefix without a gap; the prefix's length."""
        with self._hashing:
            fd: int | None = None
            buffer: bytearray | None = None
            try:
                while (item := self._next()) is not None:
                    length, data = item
                    if data is None:
                        # Read back from the file (the page cache, just written); a range the
                        # file does not hold whole leaves the hash as it was.
                        saved = self._sha.copy()
                        try:
                            if fd is None:
                                fd = os.open(self.path, os.O_RDONLY)
                            buffer = bytearray(BLOCK) if buffer is None else buffer
                            _update_from_file(self._sha, fd, self._hashed, length, buffer)
                        except OSError as err:
                            self._sha = saved
                            self._unclaim(length)
                            raise OSError(
                                f"{self.path}: no durable chunk of {length} bytes at "
                                f"{self._hashed}: {err}"
                            ) from err
                    else:
                        self._sha.update(data)
                    self._hashed += length
            finally:
                if fd is not None:
                    os.close(fd)
            return self._hashed

    def hexdigest(self, size: int) -> str | None:
        """The sha256 of the first ``size`` bytes, or None when the prefix stops short of it."""
        hashed = self.advance()
        if hashed != size:
            return None
        with self._hashing:
            return self._sha.copy().hexdigest()
