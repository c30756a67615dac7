"""The labelling state of one spooled log, and the labelled logs others may read.

``labels/<log>.json`` beside ``labels/<log>.labels.npz`` (:class:`~edge_agent.spool.Spool`
names both), written atomically, so a kill at any instant leaves the old record or the new one.

Statuses: no record or ``pending`` (to label; ``attempts`` started so far, ``reason`` the last
one given up) → ``labelling`` (written before the work starts: a record still saying so when no
labeller works on it is what a crash left, and the log is labelled again from the start) →
``labelled`` (the shard is in place, with its sha256, size, pairs and quality) or ``failed``
(with its reason; never retried on its own). A labelled record names the log's sha256: a log
of the same id with other bytes is pending again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from edge_agent.errors import SpoolError, SpoolStateError
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState, write_atomic

LABEL_STATE_SCHEMA_VERSION = 1

LabelStatus = Literal["pending", "labelling", "labelled", "failed"]


class LogLabelState(BaseModel):
    """One log's labelling record (schema version 1)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: Literal[1] = 1
    log: str
    log_sha256: str = Field(description="the log these labels are of")
    status: LabelStatus
    attempts: int = Field(0, ge=0, description="labelling runs started on this log")
    labeler_version: str
    config_hash: str = Field(description="the labelling settings' hash (the shard's own)")
    reason: str = Field("", description="why the last run was given up, or failed")
    started_ns: int = Field(0, ge=0)
    finished_ns: int | None = None
    n_pairs: int = Field(0, ge=0)
    shard_sha256: str | None = None
    shard_bytes: int = Field(0, ge=0)
    quality: dict[str, Any] = Field(default_factory=dict, description="shard_quality(shard)")


def read_label_state(path: Path) -> LogLabelState | None:
    """The record at ``path``; None when there is none.

    Raises:
        SpoolStateError: the file is not a valid record (its path is in the message).
    """
    try:
        return LogLabelState.model_validate(json.loads(path.read_bytes()))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, ValidationError) as err:
        raise SpoolStateError(f"{path}: not a valid labelling state: {err}") from err


def write_label_state(spool: Spool, state: LogLabelState) -> LogLabelState:
    """Replace the record of ``state.log`` atomically and durably."""
    write_atomic(
        spool.label_state_path(state.log), (state.model_dump_json(indent=1) + "\n").encode()
    )
    return state


@dataclass(frozen=True)
class LabelledLog:
    """A log of the spool with its label shard in place (for local training)."""

    log: str
    shard: Path
    n_pairs: int
    shard_sha256: str
    shard_bytes: int
    labeler_version: str
    config_hash: str
    quality: dict[str, Any]


class LabellingCounts(BaseModel):
    """The spool's labelling in numbers (``visc edge status``, telemetry).

    ``problems``: logs whose upload state or labelling record cannot be read; ``failures``:
    each failed log's reason.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    labelled: int = 0
    pending: int = 0
    failed: int = 0
    labelling: int = 0
    problems: int = 0
    records: int = Field(0, description="logs with a labelling record (0: labelling never ran)")
    pairs: int = Field(0, description="label pairs in the labelled logs' shards")
    shard_bytes: int = Field(0, description="disk the shards use")
    failures: dict[str, str] = Field(default_factory=dict)


@dataclass(frozen=True)
class LogLabels:
    """One spooled log and its labelling record (None: never started)."""

    log: SpoolLogState
    record: LogLabelState | None

    @property
    def status(self) -> LabelStatus:
        """The record's status; ``pending`` without one or when it is of other bytes."""
        record = self.record
        if record is None or record.log_sha256 != self.log.sha256:
            return "pending"
        return record.status


def spool_labels(
    spool: Spool | Path, problems: list[tuple[str, SpoolError]] | None = None
) -> list[LogLabels]:
    """Every log of the spool (oldest first) with its labelling record; reads only.

    A log whose upload state or labelling record cannot be read is left out (and added to
    ``problems`` when given). ``spool`` a folder: a reader's view that creates nothing.
    """
    view = spool if isinstance(spool, Spool) else _reader(spool)
    out = []
    for state in view.entries(problems, adopt=False):
        try:
            record = read_label_state(view.label_state_path(state.log))
        except SpoolError as err:
            if problems is not None:
                problems.append((state.log, err))
            continue
        out.append(LogLabels(state, record))
    return out


def labelled_logs(spool: Spool | Path) -> list[LabelledLog]:
    """The spool's logs whose label shard is in place, oldest log first; reads only.

    Safe beside a running agent: a log evicted meanwhile is left out, and every record is
    replaced atomically. Read a shard with :func:`shared.labels.read_shard`.
    """
    view = spool if isinstance(spool, Spool) else _reader(spool)
    out = []
    for item in spool_labels(view):
        record = item.record
        if item.status != "labelled" or record is None or record.shard_sha256 is None:
            continue
        shard = view.label_shard_path(item.log.log)
        if not shard.is_file():
            continue
        out.append(
            LabelledLog(
                log=item.log.log,
                shard=shard,
                n_pairs=record.n_pairs,
                shard_sha256=record.shard_sha256,
                shard_bytes=record.shard_bytes,
                labeler_version=record.labeler_version,
                config_hash=record.config_hash,
                quality=dict(record.quality),
            )
        )
    return out


def labelling_counts(spool: Spool | Path) -> LabellingCounts:
    """How many of the spool's logs are in each labelling status; reads only."""
    problems: list[tuple[str, SpoolError]] = []
    items = spool_labels(spool, problems)
    statuses = [i.status for i in items]
    done = [i.record for i in items if i.status == "labelled" and i.record is not None]
    return LabellingCounts(
        labelled=statuses.count("labelled"),
        pending=statuses.count("pending"),
        failed=statuses.count("failed"),
        labelling=statuses.count("labelling"),
        problems=len(problems),
        records=sum(1 for i in items if i.record is not None),
        pairs=sum(r.n_pairs for r in done),
        shard_bytes=sum(r.shard_bytes for r in done),
        failures={
            i.log.log: i.record.reason
            for i in items
            if i.status == "failed" and i.record is not None
        },
    )


def _reader(root: Path) -> Spool:
    """A reader's view of the spool at ``root`` (the vehicle id only names new logs)."""
    return Spool(root, "reader", 4096, create=False)
