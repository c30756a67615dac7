"""The catalog's records: small frozen dataclasses, one per table row, and the state names.

JSON-valued fields (``summary``, ``quality``, ``metrics``, ...) are plain mappings; they are
stored as JSON text and must be JSON-serialisable. Times are epoch seconds from the catalog's
clock, except a log's ``start_ns``/``end_ns``, which are the recording's int64 nanoseconds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, Final

SCHEMA_VERSION: Final = 1
"""Version of the summary's JSON form (``CatalogSummary.to_dict``); the tables have their own."""

DEFAULT_LABELER_VERSION: Final = "v3"


class LogState(StrEnum):
    """A log is stored (usable) or quarantined (kept for inspection, never labelled)."""

    STORED = "stored"
    QUARANTINED = "quarantined"


class JobState(StrEnum):
    """A labelling job: queued -> running (with a lease) -> done, or back to queued, or failed."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class JobOutcome(StrEnum):
    """How a done job ended: its log labelled, or judged too short to label (no shard).

    ``too_short``: the odometry could not initialise on a log shorter than its first
    moving-start window (e.g. a segment a crash cut to under a second); the job is done, not
    failed, because no retry or operator can make a stored log longer.
    """

    LABELLED = "labelled"
    TOO_SHORT = "too_short"


class ModelState(StrEnum):
    """A model version: candidate -> promoted or rejected; promoted -> rolled_back."""

    CANDIDATE = "candidate"
    PROMOTED = "promoted"
    REJECTED = "rejected"
    ROLLED_BACK = "rolled_back"


class RoundState(StrEnum):
    """A federated round: open -> aggregated -> closed (or open -> closed when abandoned)."""

    OPEN = "open"
    AGGREGATED = "aggregated"
    CLOSED = "closed"


@dataclass(frozen=True)
class Vehicle:
    """A registered vehicle and the ed25519 key its uploads are verified with.

    ``uploads`` False is the no-upload fleet mode: ingest refuses the vehicle's logs.
    """

    vehicle_id: str
    public_key: str  # 64 lower-case hex digits (32 raw bytes), whatever encoding was given
    created_at: float
    disabled: bool = False
    description: str = ""
    uploads: bool = True

    @property
    def public_key_bytes(self) -> bytes:
        """The raw 32-byte ed25519 public key."""
        return bytes.fromhex(self.public_key)


@dataclass(frozen=True)
class LogRecord:
    """A stored MCAP log; ``created_at`` is filled in by the catalog when left at 0."""

    vehicle_id: str
    log_id: str
    object_key: str
    sha256: str
    size_bytes: int
    duration_s: float = 0.0
    start_ns: int = 0
    end_ns: int = 0
    state: LogState = LogState.STORED
    reasons: tuple[str, ...] = ()
    created_at: float = 0.0
    summary: Mapping[str, Any] = field(default_factory=dict)

    @property
    def drive_id(self) -> str | None:
        """The drive this log is a segment of: ingest copies the recorder's ``drive_id`` log
        metadata into the summary (``summary["drive_id"]``); None for logs without one."""
        value = self.summary.get("drive_id")
        return value if isinstance(value, str) and value else None


@dataclass(frozen=True)
class Job:
    """A labelling job for one log and one labeler version."""

    job_id: int
    vehicle_id: str
    log_id: str
    labeler_version: str
    state: JobState
    attempts: int
    max_attempts: int
    lease_owner: str | None
    lease_expires_at: float | None
    error: str | None
    created_at: float
    updated_at: float
    result: Mapping[str, Any] | None = None
    outcome: JobOutcome | None = None  # set once done (catalog migration 6)


@dataclass(frozen=True)
class LabelRecord:
    """Pseudo-labels of one log by one labeler version, with their quality figures."""

    vehicle_id: str
    log_id: str
    labeler_version: str
    object_key: str
    quality: Mapping[str, Any]
    created_at: float


@dataclass(frozen=True)
class ModelRecord:
    """One version of a named model; ``promoted_at`` is the time of its latest promotion."""

    name: str
    version: str
    state: ModelState
    sha256: str
    object_key: str
    metrics: Mapping[str, Any]
    manifest: Mapping[str, Any]
    created_at: float
    promoted_at: float | None = None


@dataclass(frozen=True)
class ReleaseRecord:
    """Release ``sequence`` of model ``name``: the signed record naming ``version`` to run."""

    name: str
    sequence: int
    version: str
    record: Mapping[str, Any]
    issued_at: float


@dataclass(frozen=True)
class FedRound:
    """A federated training round over one base model version."""

    round_id: str
    model_name: str
    base_version: str
    state: RoundState
    created_at: float
    closed_at: float | None = None
    summary: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FedUpdate:
    """One vehicle's weight update to a round."""

    round_id: str
    vehicle_id: str
    object_key: str
    sha256: str
    n_samples: int
    created_at: float


@dataclass(frozen=True)
class OpenJobs:
    """The open part of the job queue, for a worker's gauges: jobs in each open state (queued,
    running, failed; 0 when none) and the running leases."""

    counts: Mapping[str, int]
    oldest_renewal: float | None  # epoch s the stalest running lease was claimed or renewed
    expired_leases: int


@dataclass(frozen=True)
class CatalogSummary:
    """Counts for ``visc status``; every state appears, with 0 when it has no rows."""

    backend: str
    url: str  # password masked
    vehicles: int
    vehicles_disabled: int
    logs: Mapping[str, int]
    jobs: Mapping[str, int]
    labels: int
    models: Mapping[str, int]
    latest_promoted: Mapping[str, str]  # model name -> version
    rounds: Mapping[str, int]
    job_outcomes: Mapping[str, int] = field(default_factory=dict)  # done jobs by outcome

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with ``schema_version``."""
        return {"schema_version": SCHEMA_VERSION, **asdict(self)}
