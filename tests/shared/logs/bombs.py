"""Hostile MCAP bytes: chunks that claim or inflate to far more than any real log holds.

Everything is built in memory from zeros, streamed through the compressor a MiB at a time, so
making a 1 GiB bomb never holds 1 GiB. The tests, the RSS benchmark and the fuzz seeds use these.
"""

from __future__ import annotations

import struct
import zlib

import lz4.frame
import zstandard
from mcap.opcode import Opcode

MAGIC = b"\x89MCAP0\r\n"
KiB, MiB, GiB, TiB = 1 << 10, 1 << 20, 1 << 30, 1 << 40
_PIECE = bytes(MiB)


def record(op: int, body: bytes) -> bytes:
    """One MCAP record: opcode, uint64 length, body."""
    return struct.pack("<BQ", op, len(body)) + body


def header(library: str = "") -> bytes:
    """A Header record (profile ``ros2``)."""
    name = library.encode()
    return record(
        Opcode.HEADER, struct.pack("<I", 4) + b"ros2" + struct.pack("<I", len(name)) + name
    )


def chunk(compressed: bytes, compression: str, claimed: int, *, crc: int = 0) -> bytes:
    """A Chunk record over ``compressed``, whose header claims ``claimed`` bytes decompressed."""
    name = compression.encode()
    body = (
        struct.pack("<QQQII", 0, 0, claimed, crc, len(name))
        + name
        + struct.pack("<Q", len(compressed))
        + compressed
    )
    return record(Opcode.CHUNK, body)


def zstd_zeros(size: int) -> bytes:
    """``size`` zero bytes as one zstd frame without a content size (streamed; ~33 KB per GiB)."""
    compressor = zstandard.ZstdCompressor(level=3).compressobj()
    parts = [compressor.compress(_PIECE[: min(MiB, size - at)]) for at in range(0, size, MiB)]
    return b"".join(parts) + compressor.flush()


def lz4_zeros(size: int) -> bytes:
    """``size`` zero bytes as one lz4 frame (lz4 tops out near 250:1, ~4 MiB per GiB)."""
    compressor = lz4.frame.LZ4FrameCompressor()
    parts = [compressor.begin()]
    parts += [compressor.compress(_PIECE[: min(MiB, size - at)]) for at in range(0, size, MiB)]
    return b"".join(parts) + compressor.flush()


def compress(data: bytes, compression: str) -> bytes:
    """``data`` compressed as an MCAP chunk would hold it."""
    if compression == "zstd":
        return zstandard.ZstdCompressor().compress(data)
    if compression == "lz4":
        return bytes(lz4.frame.compress(data))
    return data


def tiny_claim_bomb(claimed: int = TiB) -> bytes:
    """107 bytes: a header and one zstd chunk of 16 zeros that claims ``claimed`` bytes."""
    return MAGIC + header("bombtest") + chunk(zstd_zeros(16), "zstd", claimed)


def inflating_log(
    inflated: int, compression: str = "zstd", *, claimed: int | None = None, cut: int = 0
) -> bytes:
    """A log whose one chunk inflates to ``inflated`` zero bytes; its header claims ``claimed``
    (default: the truth). ``cut`` > 0 drops that many bytes off the end (a cut upload)."""
    payload = zstd_zeros(inflated) if compression == "zstd" else lz4_zeros(inflated)
    data = MAGIC + header() + chunk(payload, compression, inflated if claimed is None else claimed)
    return data[: len(data) - cut] if cut else data


def many_chunks(count: int, inflated: int, compression: str = "zstd") -> bytes:
    """``count`` honest chunks of ``inflated`` zero bytes each (each within a per-chunk bound)."""
    zeros = bytes(inflated)
    payload = zstd_zeros(inflated) if compression == "zstd" else compress(zeros, compression)
    one = chunk(payload, compression, inflated, crc=zlib.crc32(zeros))
    return MAGIC + header() + one * count
