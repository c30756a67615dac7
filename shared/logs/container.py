"""The MCAP container: raw messages out of a file, through its index or by a tolerant scan.

A complete file is read through its summary (schemas, channels, statistics, chunk indexes). A
file without a footer, as a crashed recorder leaves it, is scanned from the start: every complete
record is returned, and so are the complete messages of a chunk the cut went through (a zstd or
lz4 stream decodes up to its last complete block); the scan then stops and says why.

Reading is bounded (:class:`~shared.logs.limits.DecompressionLimits`): no record larger than a
full chunk is read into memory, and a chunk, or a pass over the file, that would decompress past
its bound raises :class:`~shared.logs.errors.DecompressionLimitError` before it is inflated.
"""

from __future__ import annotations

import contextlib
import heapq
import io
import os
import struct
import zlib
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, NamedTuple

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Header, Metadata, MetadataIndex, Schema, Statistics

from shared.logs.chunks import (
    FOOTER_SIZE,
    MAGIC,
    MESSAGE_HEAD,
    MESSAGE_HEAD_SIZE,
    PARSE_ERRORS,
    RECORD_HEAD,
    UnsupportedCompressionError,
    chunk_contents,
    iter_records,
    op_name,
    read_record,
)
from shared.logs.errors import DecompressionLimitError, LogError, LogNotFoundError
from shared.logs.limits import (
    DEFAULT_LIMITS,
    ChunkLimitError,
    DecompressionBudget,
    DecompressionLimits,
)


@dataclass(frozen=True)
class ChannelInfo:
    """A channel with its schema resolved."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    metadata: dict[str, str]


class RawMessage(NamedTuple):
    """A message as stored: channel, times, and the serialised bytes (a view into its chunk)."""

    channel: ChannelInfo
    log_time: int
    publish_time: int
    sequence: int
    data: memoryview


@dataclass
class Summary:
    """The parts of an MCAP summary section this package uses."""

    statistics: Statistics | None
    chunk_indexes: list[ChunkIndex]
    metadata_indexes: list[MetadataIndex]


@dataclass
class ScanReport:
    """What the last pass over the data section found."""

    truncated: bool = False
    reason: str = ""
    valid_end: int = 8  # offset just past the last complete record
    chunks: int = 0
    partial_chunk_messages: int = 0
    compressions: set[str] = field(default_factory=set)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


class McapFile:
    """An open MCAP file; use as a context manager. Raises LogError if it is not an MCAP.

    ``limits`` bounds what each pass over its messages may decompress.
    """

    def __init__(self, path: Path | str, limits: DecompressionLimits = DEFAULT_LIMITS) -> None:
        self.path = Path(path)
        self.limits = limits
        try:
            self._f: IO[bytes] = open(self.path, "rb")  # noqa: SIM115 (closed by close())
        except FileNotFoundError as err:
            raise LogNotFoundError(f"{self.path}: no such log file") from err
        except OSError as err:
            raise LogError(f"{self.path}: cannot open: {err}") from err
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise

    def _open(self) -> None:
        self.size = os.fstat(self._f.fileno()).st_size
        magic = self._f.read(8)
        if self.size == 0:
            raise LogError(f"{self.path}: not an MCAP file (empty)")
        if magic != MAGIC:
            raise LogError(f"{self.path}: not an MCAP file (bad magic)")
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self.profile = ""
        self.library = ""
        self.report = ScanReport()
        self._zstd = zstandard.ZstdDecompressor(max_window_size=self.limits.zstd_window_bytes)
        head = self._f.read(9)
        if len(head) == 9 and head[0] == Opcode.HEADER:
            (length,) = struct.unpack_from("<Q", head, 1)
            body = self._f.read(min(length, self.limits.record_bytes))
            if len(body) == length:
                with contextlib.suppress(*PARSE_ERRORS):
                    header = read_record(Header, body)
                    self.profile, self.library = header.profile, header.library
        self.has_footer = False
        self.summary = self._read_summary()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # --- summary ----------------------------------------------------------------------------
    def _read_summary(self) -> Summary | None:
        if self.size < 8 + FOOTER_SIZE + 8:
            return None
        self._f.seek(self.size - FOOTER_SIZE - 8)
        tail = self._f.read(FOOTER_SIZE + 8)
        if tail[-8:] != MAGIC or tail[:9] != RECORD_HEAD.pack(Opcode.FOOTER, 20):
            return None
        self.has_footer = True
        summary_start, _, summary_crc = struct.unpack_from("<QQI", tail, 9)
        footer_start = self.size - FOOTER_SIZE - 8
        if summary_start == 0 or not 8 < summary_start <= footer_start:
            return None
        if footer_start - summary_start > self.limits.record_bytes:
            return None  # far larger than any real summary: the scan does without it
        self._f.seek(summary_start)
        section = self._f.read(footer_start - summary_start)
        if summary_crc and zlib.crc32(tail[:25], zlib.crc32(section)) != summary_crc:
            return None  # a damaged summary: the scan does without it
        summary = Summary(None, [], [])
        try:
            for op, body in iter_records(memoryview(section)):
                if op == Opcode.SCHEMA:
                    self._add_schema(read_record(Schema, body))
                elif op == Opcode.CHANNEL:
                    self._add_channel(read_record(Channel, body))
                elif op == Opcode.STATISTICS:
                    summary.statistics = read_record(Statistics, body)
                elif op == Opcode.CHUNK_INDEX:
                    summary.chunk_indexes.append(read_record(ChunkIndex, body))
                elif op == Opcode.METADATA_INDEX:
                    summary.metadata_indexes.append(read_record(MetadataIndex, body))
        except PARSE_ERRORS:
            return None
        return summary

    @property
    def indexed(self) -> bool:
        """Whether messages are read through chunk indexes."""
        return self.summary is not None and bool(self.summary.chunk_indexes)

    # --- schemas and channels ---------------------------------------------------------------
    def _add_schema(self, schema: Schema) -> None:
        self.schemas[schema.id] = schema

    def _add_channel(self, channel: Channel) -> None:
        if channel.id in self.channels:
            return
        schema = self.schemas.get(channel.schema_id)
        self.channels[channel.id] = ChannelInfo(
            channel.id,
            channel.topic,
            channel.message_encoding,
            schema.name if schema else "",
            schema.encoding if schema else "",
            bytes(schema.data) if schema else b"",
            dict(channel.metadata),
        )

    # --- messages ---------------------------------------------------------------------------
    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Every message in file order (by chunk offset when indexed)."""
        summary = self.summary
        budget = self._budget()
        if summary is None or not summary.chunk_indexes:
            yield from self._scan(topics, budget=budget)
            return
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            yield from self._indexed_chunk(index, topics, budget)

    def ordered_messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Every message in log-time order (file order among equal times)."""
        summary = self.summary
        budget = self._budget()
        if summary is None or not summary.chunk_indexes:
            yield from sorted(self._scan(topics, budget=budget), key=lambda m: m.log_time)
            return
        chunks = sorted(
            summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)
        )
        heap: list[tuple[int, int, RawMessage]] = []
        order = 0
        i = 0
        while i < len(chunks) or heap:
            while i < len(chunks) and (not heap or chunks[i].message_start_time <= heap[0][0]):
                for message in self._indexed_chunk(chunks[i], topics, budget):
                    heapq.heappush(heap, (message.log_time, order, message))
                    order += 1
                i += 1
            if heap:
                yield heapq.heappop(heap)[2]

    def _budget(self) -> DecompressionBudget:
        return DecompressionBudget(self.limits, self.size)

    def _indexed_chunk(
        self, index: ChunkIndex, topics: Collection[str] | None, budget: DecompressionBudget
    ) -> list[RawMessage]:
        offsets = index.message_index_offsets
        if topics is not None and offsets and not any(self._topic(c) in topics for c in offsets):
            return []
        offset = index.chunk_start_offset
        self._f.seek(offset)
        head = self._f.read(9)
        where = f"{self.path}: chunk at offset {offset}"
        if len(head) < 9 or head[0] != Opcode.CHUNK:
            raise LogError(f"{where} is missing (the chunk index points elsewhere)")
        (length,) = struct.unpack_from("<Q", head, 1)
        self._check_record(length, offset)
        body = self._f.read(length)
        if len(body) != length:
            raise LogError(f"{where} is cut short")
        try:
            return self._chunk(memoryview(body), topics, budget, offset, partial=False)
        except PARSE_ERRORS as err:
            raise LogError(f"{where}: {err}") from err

    def _check_record(self, length: int, offset: int, name: str = "chunk") -> None:
        """DecompressionLimitError for a record too large to read into memory."""
        if length > self.limits.record_bytes:
            raise DecompressionLimitError(
                f"{self.path}: {name} at offset {offset} is {length} bytes long, over the "
                f"{self.limits.record_bytes}-byte bound of one record"
            )

    def _topic(self, channel_id: int) -> str | None:
        channel = self.channels.get(channel_id)
        return channel.topic if channel else None

    def _chunk(
        self,
        body: memoryview,
        topics: Collection[str] | None,
        budget: DecompressionBudget,
        offset: int,
        *,
        partial: bool,
    ) -> list[RawMessage]:
        try:
            compression, data = chunk_contents(body, self._zstd, budget, partial=partial)
        except UnsupportedCompressionError as err:
            raise LogError(f"{self.path}: {err}") from err
        except ChunkLimitError as err:
            raise DecompressionLimitError(f"{self.path}: chunk at offset {offset} {err}") from err
        self.report.compressions.add(compression or "none")
        out = []
        for op, record in iter_records(memoryview(data), partial=partial):
            if op == Opcode.MESSAGE:
                channel_id, sequence, log_time, publish_time = MESSAGE_HEAD.unpack_from(record)
                channel = self.channels.get(channel_id)
                if channel is None:
                    raise ValueError(f"message on unknown channel {channel_id}")
                if topics is None or channel.topic in topics:
                    data_view = record[MESSAGE_HEAD_SIZE:]
                    out.append(RawMessage(channel, log_time, publish_time, sequence, data_view))
            elif op == Opcode.SCHEMA:
                self._add_schema(read_record(Schema, record))
            elif op == Opcode.CHANNEL:
                self._add_channel(read_record(Channel, record))
        return out

    # --- the tolerant scan ------------------------------------------------------------------
    def _scan(
        self,
        topics: Collection[str] | None = None,
        *,
        chunks: bool = True,
        budget: DecompressionBudget | None = None,
    ) -> Iterator[RawMessage]:
        """Read records from the start to the footer or to the first incomplete record.

        Records it does not use are skipped unread; one it must read that is larger than the
        one-record bound raises DecompressionLimitError.
        """
        budget = budget if budget is not None else self._budget()
        report = self.report = ScanReport()
        f = self._f
        f.seek(8)
        pos = 8
        handlers: dict[int, Callable[[memoryview], None]] = {
            Opcode.HEADER: lambda b: None,
            Opcode.SCHEMA: lambda b: self._add_schema(read_record(Schema, b)),
            Opcode.CHANNEL: lambda b: self._add_channel(read_record(Channel, b)),
            Opcode.METADATA: lambda b: _keep_metadata(report, read_record(Metadata, b)),
        }
        while True:
            head = f.read(9)
            if len(head) < 9:
                report.truncated = True
                report.reason = f"no footer: the file ends at offset {self.size}" + (
                    " inside a record header" if head else ""
                )
                return
            op, length = RECORD_HEAD.unpack(head)
            name = op_name(op)
            if pos + 9 + length > self.size:
                report.truncated = True
                report.reason = f"the file ends inside a {name} record at offset {pos}"
                if op == Opcode.CHUNK and chunks:
                    self._check_record(self.size - pos - 9, pos)
                    try:
                        rest = memoryview(f.read())
                        partial = self._chunk(rest, topics, budget, pos, partial=True)
                    except PARSE_ERRORS:
                        partial = []
                    report.partial_chunk_messages = len(partial)
                    yield from partial
                return
            found: list[RawMessage] = []
            try:
                if (op == Opcode.CHUNK and not chunks) or (
                    op not in handlers and op not in (Opcode.CHUNK, Opcode.MESSAGE)
                ):
                    f.seek(length, io.SEEK_CUR)
                else:
                    self._check_record(length, pos, name)
                    body = memoryview(f.read(length))
                    if op == Opcode.CHUNK:
                        found = self._chunk(body, topics, budget, pos, partial=False)
                        report.chunks += 1
                    elif op == Opcode.MESSAGE:
                        found = self._loose_message(body, topics)
                    elif op in handlers:
                        handlers[op](body)
            except PARSE_ERRORS as err:
                report.truncated = True
                report.reason = f"malformed {name} record at offset {pos}: {err}"
                return
            pos += 9 + length
            report.valid_end = pos
            yield from found
            if op == Opcode.FOOTER:
                if f.read(8) != MAGIC:
                    report.truncated = True
                    report.reason = "the closing magic after the footer is missing or cut"
                return

    def _loose_message(self, body: memoryview, topics: Collection[str] | None) -> list[RawMessage]:
        channel_id, sequence, log_time, publish_time = MESSAGE_HEAD.unpack_from(body)
        channel = self.channels.get(channel_id)
        if channel is None:
            raise ValueError(f"message on unknown channel {channel_id}")
        if topics is not None and channel.topic not in topics:
            return []
        return [RawMessage(channel, log_time, publish_time, sequence, body[MESSAGE_HEAD_SIZE:])]

    def index_spans(self) -> dict[int, tuple[int, int, int]] | None:
        """(count, first, last log time) per channel from the message indexes, None if absent."""
        summary = self.summary
        if summary is None or not summary.chunk_indexes:
            return None
        spans: dict[int, tuple[int, int, int]] = {}
        for index in summary.chunk_indexes:
            if not index.message_index_length:
                return None
            self._f.seek(index.chunk_start_offset + index.chunk_length)
            self._check_record(index.message_index_length, index.chunk_start_offset, "index")
            section = memoryview(self._f.read(index.message_index_length))
            try:
                for op, body in iter_records(section):
                    if op != Opcode.MESSAGE_INDEX or len(body) < 6:
                        continue
                    (channel_id,) = struct.unpack_from("<H", body)
                    times = np.frombuffer(body, "<u8", offset=6).reshape(-1, 2)[:, 0]
                    if len(times):
                        n, first, last = spans.get(channel_id, (0, 2**64, 0))
                        spans[channel_id] = (
                            n + len(times),
                            min(first, int(times.min())),
                            max(last, int(times.max())),
                        )
            except ValueError as err:
                raise LogError(
                    f"{self.path}: message index of chunk {index.chunk_start_offset}: {err}"
                ) from err
        return spans

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name, through the index or by a scan that skips chunk contents."""
        if self.summary is not None and self.summary.metadata_indexes:
            out = {}
            for index in self.summary.metadata_indexes:
                self._f.seek(index.offset + 9)
                self._check_record(index.length, index.offset, "metadata")
                try:
                    record = read_record(Metadata, self._f.read(index.length - 9))
                except PARSE_ERRORS as err:
                    raise LogError(f"{self.path}: metadata at {index.offset}: {err}") from err
                out[record.name] = dict(record.metadata)
            return out
        saved = self.report
        for _ in self._scan(chunks=False):
            pass
        found, self.report = self.report.metadata, saved
        return found


def _keep_metadata(report: ScanReport, record: Metadata) -> None:
    report.metadata[record.name] = dict(record.metadata)
