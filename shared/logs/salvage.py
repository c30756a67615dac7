"""Rewriting what survives of a cut log as a new, complete, indexed MCAP (:func:`salvage`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.writer import CompressionType, Writer

from shared.files import atomic_writer
from shared.logs.container import McapFile
from shared.logs.errors import LogError
from shared.logs.schemas import PROFILE
from shared.logs.topics import LOG_SCHEMA_VERSION
from shared.logs.writer import LIBRARY, MiB


@dataclass(frozen=True)
class SalvageReport:
    """What :func:`salvage` recovered; ``bytes_valid`` is where the last complete record ends."""

    path_in: Path
    path_out: Path
    truncated: bool
    reason: str
    messages: int
    partial_chunk_messages: int
    bytes_in: int
    bytes_valid: int
    topics: dict[str, int] = field(default_factory=dict)
    schema_version: int = LOG_SCHEMA_VERSION


def salvage(path_in: Path | str, path_out: Path | str) -> SalvageReport:
    """Copy every complete message (and the metadata) of a log into a new indexed file.

    The bytes of each message are copied as they are, with their channels, schemas, times and
    sequence numbers. A ``visc_salvage`` metadata record says what was cut. The output is
    written to ``path_out`` atomically and durably (:mod:`shared.files`).
    """
    path_in, path_out = Path(path_in), Path(path_out)
    counts: dict[str, int] = {}
    with McapFile(path_in) as f:
        try:
            with atomic_writer(path_out) as out:
                writer = Writer(out, chunk_size=MiB, compression=CompressionType.ZSTD)
                writer.start(
                    profile=f.profile or PROFILE, library=f"{f.library}; salvaged by {LIBRARY}"
                )
                schema_ids: dict[tuple[str, str, bytes], int] = {}
                channel_ids: dict[int, int] = {}
                for m in f.messages():
                    channel = m.channel
                    out_id = channel_ids.get(channel.id)
                    if out_id is None:
                        schema_id = 0
                        if channel.schema_name:
                            key = (
                                channel.schema_name,
                                channel.schema_encoding,
                                channel.schema_data,
                            )
                            if key not in schema_ids:
                                schema_ids[key] = writer.register_schema(*key)
                            schema_id = schema_ids[key]
                        out_id = writer.register_channel(
                            channel.topic, channel.message_encoding, schema_id, channel.metadata
                        )
                        channel_ids[channel.id] = out_id
                    writer.add_message(
                        out_id, m.log_time, bytes(m.data), m.publish_time, m.sequence
                    )
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
                scan = f.report
                truncated = not f.indexed and scan.truncated
                for name, values in f.metadata().items():
                    writer.add_metadata(name, values)
                writer.add_metadata(
                    "visc_salvage",
                    {
                        "source": path_in.name,
                        "truncated": str(truncated).lower(),
                        "reason": scan.reason if truncated else "",
                        "bytes_in": str(f.size),
                    },
                )
                writer.finish()
        except OSError as err:
            raise LogError(f"{path_out}: cannot write the salvaged log: {err}") from err
        return SalvageReport(
            path_in=path_in,
            path_out=path_out,
            truncated=truncated,
            reason=scan.reason if truncated else "",
            messages=sum(counts.values()),
            partial_chunk_messages=scan.partial_chunk_messages if truncated else 0,
            bytes_in=f.size,
            bytes_valid=scan.valid_end if truncated else f.size,
            topics=counts,
        )
