"""MCAP framing: records in a buffer, and the decompressed records of a chunk.

Every MCAP record is an opcode byte, a uint64 length and that many bytes. A chunk record holds
its own records, compressed (zstd, lz4 or not at all); a chunk cut short still yields what its
compressed stream decodes to, record by complete record. Decompression is bounded
(:mod:`shared.logs.limits`): a chunk's claimed size is checked before it is decompressed, and
its stream is never decoded past that size.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode

from shared.logs.limits import ChunkLimitError, DecompressionBudget

MAGIC = b"\x89MCAP0\r\n"
FOOTER_SIZE = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
RECORD_HEAD = struct.Struct("<BQ")
MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
MESSAGE_HEAD_SIZE = MESSAGE_HEAD.size
_LZ4_PIECE = 1 << 20
#: What malformed bytes raise while they are parsed.
PARSE_ERRORS = (McapError, struct.error, ValueError, UnicodeDecodeError, zstandard.ZstdError)


class UnsupportedCompressionError(Exception):
    """A chunk compressed with something other than zstd or lz4."""


def op_name(op: int) -> str:
    """The record type's name, or its hex code when MCAP defines none."""
    try:
        return Opcode(op).name
    except ValueError:
        return f"0x{op:02x}"


def read_record(record_type: Any, body: bytes | memoryview) -> Any:
    """Parse one record body with the mcap library's record class."""
    return record_type.read(ReadDataStream(io.BytesIO(body)))


def iter_records(data: memoryview, *, partial: bool = False) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of each record in a buffer; with ``partial`` a cut last record ends it."""
    pos, end = 0, len(data)
    while pos < end:
        if pos + 9 > end:
            if partial:
                return
            raise ValueError(f"record header cut at byte {pos}")
        op, length = RECORD_HEAD.unpack_from(data, pos)
        if pos + 9 + length > end:
            if partial:
                return
            raise ValueError(f"record at byte {pos} runs past the end")
        yield op, data[pos + 9 : pos + 9 + length]
        pos += 9 + length


def chunk_contents(
    body: memoryview,
    zstd: zstandard.ZstdDecompressor,
    budget: DecompressionBudget,
    *,
    partial: bool,
) -> tuple[str, memoryview]:
    """(compression, decompressed records) of a chunk body, its size and CRC checked if whole.

    The size the chunk claims is taken from ``budget`` before anything is decompressed
    (ChunkLimitError past a bound); the stream is then decoded into a buffer of that size, and a
    stream that would decode past it raises ChunkLimitError as well.
    """
    _, _, size, crc, name_len = struct.unpack_from("<QQQII", body, 0)
    compression = bytes(body[32 : 32 + name_len]).decode()
    (records_len,) = struct.unpack_from("<Q", body, 32 + name_len)
    compressed = body[40 + name_len : 40 + name_len + records_len]
    if not partial and len(compressed) != records_len:
        raise ValueError("chunk records run past the chunk")
    if compression not in ("", "zstd", "lz4"):
        raise UnsupportedCompressionError(f"unsupported chunk compression {compression!r}")
    budget.claim(size)
    data = _decompress(compression, compressed, size, zstd, budget.limits.zstd_window_bytes)
    if not partial:
        if len(data) != size:
            raise ValueError(f"chunk holds {len(data)} bytes, its header says {size}")
        if crc and zlib.crc32(data) != crc:
            raise ValueError("chunk fails its CRC")
    return compression, data


def _decompress(
    compression: str, data: memoryview, size: int, zstd: zstandard.ZstdDecompressor, window: int
) -> memoryview:
    """At most ``size`` bytes of the stream: fewer if it ends first, ChunkLimitError if longer."""
    if compression == "":
        return data
    most = size + 1  # one byte more than claimed: room to see a stream run on past it
    out = _zstd(data, most, zstd, window) if compression == "zstd" else _lz4(data, most)
    if len(out) > size:
        raise ChunkLimitError(f"decompresses past the {size} bytes its header claims")
    return out


def _zstd(data: memoryview, most: int, zstd: zstandard.ZstdDecompressor, window: int) -> memoryview:
    try:
        asked = zstandard.get_frame_parameters(data).window_size
    except zstandard.ZstdError:
        asked = 0  # a short or odd first frame: the stream itself says what is wrong
    if asked > window:
        raise ChunkLimitError(f"asks for a zstd window of {asked} bytes, over {window}")
    out = bytearray(most)
    view, filled = memoryview(out), 0
    with zstd.stream_reader(data, read_across_frames=True) as reader:
        while filled < most:
            got = reader.readinto(view[filled:])
            if not got:
                break
            filled += got
    return view[:filled].toreadonly()


def _lz4(data: memoryview, most: int) -> memoryview:
    # In pieces into one buffer: the binding's own output for a large max_length is a second
    # full-size copy.
    decompressor = lz4.frame.LZ4FrameDecompressor()
    out = bytearray(most)
    filled, source = 0, data
    try:
        while filled < most and not decompressor.eof:
            piece = decompressor.decompress(source, max_length=min(_LZ4_PIECE, most - filled))
            source = memoryview(b"")
            if not piece:
                break  # the input ends before the frame does (a cut chunk)
            out[filled : filled + len(piece)] = piece
            filled += len(piece)
    except RuntimeError as err:  # what the lz4 binding raises for a malformed frame
        raise ValueError(f"lz4: {err}") from err
    return memoryview(out)[:filled].toreadonly()
