"""Byte-stream plumbing shared by the backends: hashing as data passes, regrouping into parts.

Everything here works a chunk at a time, so objects of any size pass in bounded memory.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator
from typing import BinaryIO, Protocol, TypeAlias, TypeVar

from shared.store.errors import ChecksumMismatchError
from shared.store.info import ObjectInfo

Chunk: TypeAlias = bytes | bytearray | memoryview
C = TypeVar("C", bytes, bytearray, memoryview, Chunk)


class Tally:
    """Running size and sha256 of the bytes seen so far."""

    def __init__(self) -> None:
        self.size = 0
        self._digest = hashlib.sha256()
        self._trusted: str | None = None

    @classmethod
    def trusted(cls, size: int, sha256: str) -> Tally:
        """A tally of ``size`` bytes its caller already hashed to ``sha256`` (nothing is read)."""
        tally = cls()
        tally.size, tally._trusted = size, sha256
        return tally

    def update(self, chunk: Chunk) -> None:
        """Add ``chunk`` (its bytes: a memoryview of wider items counts every byte)."""
        if self._trusted is not None:
            raise ValueError("a trusted tally takes no more bytes")
        self.size += chunk.nbytes if isinstance(chunk, memoryview) else len(chunk)
        self._digest.update(chunk)

    def hexdigest(self) -> str:
        """The sha256 of everything added."""
        return self._trusted if self._trusted is not None else self._digest.hexdigest()


def check_digest(key: str, expected: str | None, actual: str) -> None:
    """Raise :class:`ChecksumMismatchError` when an expected sha256 is not the actual one."""
    if expected is not None and expected != actual:
        raise ChecksumMismatchError(
            f"object {key}: the data has sha256 {actual}, expected {expected}; nothing was stored"
        )


def verified(key: str, chunks: Iterable[bytes], info: ObjectInfo) -> Iterator[bytes]:
    """Yield ``chunks``, then raise ChecksumMismatchError if they are not ``info``'s content."""
    tally = Tally()
    for chunk in chunks:
        tally.update(chunk)
        yield chunk
    actual = tally.hexdigest()
    if tally.size != info.size or actual != info.sha256:
        raise ChecksumMismatchError(
            f"object {key} is corrupt: read {tally.size} bytes with sha256 {actual}, "
            f"recorded {info.size} bytes with sha256 {info.sha256}"
        )


def tallied(chunks: Iterable[C], tally: Tally) -> Iterator[C]:
    """Yield ``chunks``, adding each to ``tally`` on the way."""
    for chunk in chunks:
        tally.update(chunk)
        yield chunk


def drain(head: list[bytes], rest: Iterable[C]) -> Iterator[bytes | C]:
    """Yield the chunks of ``head``, dropping each from the list as it goes, then ``rest``."""
    head.reverse()
    while head:
        yield head.pop()
    yield from rest


def file_chunks(stream: BinaryIO, chunk_size: int) -> Iterator[bytes]:
    """Read a binary file object to its end in ``chunk_size`` blocks."""
    while block := stream.read(chunk_size):
        yield block


def slices(view: memoryview, size: int) -> Iterator[memoryview]:
    """``size``-byte slices of a byte view, sharing its buffer (no copy)."""
    for start in range(0, len(view), size):
        yield view[start : start + size]


def parts(chunks: Iterable[Chunk], size: int) -> Iterator[bytearray]:
    """Regroup ``chunks`` into ``size``-byte parts (the last may be shorter).

    One buffer is filled and yielded again and again, so memory stays at one part: the consumer
    must be done with a part before it asks for the next.
    """
    part = bytearray(size)
    filled = 0
    for chunk in chunks:
        view = memoryview(chunk).cast("B")
        while view:
            take = min(size - filled, len(view))
            part[filled : filled + take] = view[:take]
            filled += take
            view = view[take:]
            if filled == size:
                yield part
                filled = 0
    if filled:
        del part[filled:]
        yield part


class Readable(Protocol):
    """A binary file that can read into a caller's buffer."""

    def readinto(self, buffer: memoryview, /) -> int | None: ...


def file_parts(stream: Readable, size: int) -> Iterator[bytearray]:
    """Read a file in ``size``-byte parts into one reused buffer (see :func:`parts`)."""
    part = bytearray(size)
    filled = 0
    with memoryview(part) as view:
        while True:
            filled = 0
            while filled < size and (count := stream.readinto(view[filled:])):
                filled += count
            if filled < size:
                break
            yield part
    if filled:
        del part[filled:]
        yield part
