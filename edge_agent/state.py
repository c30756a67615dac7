"""The upload state of one spooled log: a small JSON sidecar kept beside the log itself.

``ready/<log>.mcap`` has ``ready/<log>.json``, written atomically (temp file, fsync, rename,
directory fsync), so a kill -9 at any instant leaves either the old state or the new one. The
server's status is the truth about which chunks it holds; ``acked`` is what this agent last
knew, so a restart can tell the operator the progress before it asks.

States: ``recorded`` (not sent yet) → ``uploading`` (some chunks acked) → ``committed`` (the
server stored the object) or ``quarantined`` (the server set it aside, ``reasons`` say why);
``rejected`` means the server refused the request as invalid, so it is never retried on its own.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from edge_agent import ranges
from edge_agent.errors import SpoolError, SpoolStateError
from edge_agent.uncertainty import SegmentUncertainty
from shared import files

STATE_SCHEMA_VERSION = 1

UploadState = Literal["recorded", "uploading", "committed", "quarantined", "rejected"]
#: States in which the server holds the log, so it may be evicted from the spool.
ON_SERVER: frozenset[str] = frozenset({"committed", "quarantined"})
#: States the uploader still works on.
PENDING: frozenset[str] = frozenset({"recorded", "uploading"})


class SpoolLogState(BaseModel):
    """One log's sidecar (schema version 1; ``uncertainty`` is an additive, optional field)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: int = STATE_SCHEMA_VERSION
    log: str
    vehicle: str
    sha256: str
    size: int = Field(gt=0)
    chunk_size: int = Field(gt=0)
    state: UploadState = "recorded"
    acked: tuple[tuple[int, int], ...] = ()
    priority: int = 0
    pinned: bool = False
    created_ns: int = Field(ge=0, description="wall-clock time the log entered the spool")
    source: str = Field("recorder", description="recorder, salvage, import or adopted")
    origin: str | None = Field(None, description="an imported file's name, e.g. a user's bag")
    object_key: str | None = None
    reasons: tuple[str, ...] = ()
    bytes_sent: int = Field(0, ge=0, description="chunk bytes this agent sent (all attempts)")
    uncertainty: SegmentUncertainty | None = Field(
        None, description="what the running model got wrong on it (edge_agent.uncertainty)"
    )

    @property
    def score(self) -> float | None:
        """The upload score of :mod:`edge_agent.uncertainty`; None before any inference."""
        return None if self.uncertainty is None else self.uncertainty.score

    @property
    def n_chunks(self) -> int:
        """Chunks of ``chunk_size``, every one full but the last."""
        return -(-self.size // self.chunk_size)

    @property
    def acked_chunks(self) -> int:
        return ranges.count(self.acked, self.n_chunks)

    @property
    def on_server(self) -> bool:
        return self.state in ON_SERVER

    @property
    def pending(self) -> bool:
        return self.state in PENDING


def read_state(path: Path) -> SpoolLogState:
    """Parse a sidecar, or raise SpoolStateError naming it."""
    try:
        data = json.loads(path.read_bytes())
        return SpoolLogState.model_validate(data)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, ValidationError) as err:
        raise SpoolStateError(f"{path}: not a valid log state sidecar: {err}") from err


def write_state(path: Path, state: SpoolLogState) -> None:
    """Replace the sidecar at ``path`` atomically and durably."""
    write_atomic(path, (state.model_dump_json(indent=1) + "\n").encode())


def write_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically and durably (:mod:`shared.files`), or raise
    SpoolError naming it."""
    try:
        files.write_atomic(path, data)
    except OSError as err:
        raise SpoolError(f"{path}: cannot write: {err}") from err
