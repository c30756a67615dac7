"""The ingest service's settings: the common :class:`~shared.config.Settings` plus ``ingest``.

Every field can come from the config file (``[ingest]``), the environment
(``VISC_INGEST__MAX_CHUNK_BYTES=...``) or the command line of ``visc ingest``.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator, model_validator

from shared.catalog import DEFAULT_LABELER_VERSION
from shared.config import MiB, Section, Settings
from shared.errors import InvalidInputError
from shared.ids import validate_id
from shared.logs import TopicNames
from shared.protocol import DEFAULT_WINDOW_S

# A request's signed fields, metadata (at most 16 KiB of characters) and encoding around its
# payload: what zenoh.max_message_bytes must hold beyond the payload itself.
REQUEST_HEADROOM_BYTES = 64 * 1024

GiB = 1 << 30


class ValidationSettings(Section):
    """What a log must satisfy to be labelled; a log that fails goes to quarantine."""

    min_imu_hz: float = Field(80.0, ge=0)
    min_image_hz: float = Field(8.0, ge=0)
    min_radar_hz: float = Field(8.0, ge=0)
    min_duration_s: float = Field(0.5, ge=0)
    max_chunk_decompressed_bytes: int = Field(
        32 * MiB,
        ge=1,
        description="a chunk claiming more is refused unread (decompression_bomb); real chunks "
        "are ~1 MiB (the recorder), 4 MiB (MCAP tools), one raw 4K image is 24 MiB",
    )
    max_log_decompressed_bytes: int = Field(
        16 * GiB, ge=1, description="all chunks of a log together (4 x max_log_bytes)"
    )
    max_decompression_ratio: float = Field(
        100.0,
        gt=0,
        description="decompressed bytes per byte of the log past the first chunk (real: 1.05)",
    )


class IngestSection(Section):
    """The ingest service: staging, limits, replay window, concurrency, metrics."""

    staging_dir: Path | None = Field(None, description="default DATA_DIR/ingest")
    max_chunk_bytes: int = Field(2 * MiB, ge=1)
    min_chunk_bytes: int = Field(
        4096,
        ge=1,
        description="smallest chunk_size of a log longer than one chunk (the edge's own "
        "minimum): each chunk costs a journal record and an entry in memory",
    )
    max_log_bytes: int = Field(4 * GiB, ge=1)
    replay_window_s: float = Field(DEFAULT_WINDOW_S, gt=0)
    abandoned_after_s: float = Field(
        86400.0,
        gt=0,
        description="drop uploads no chunk arrived for this long (at start and every "
        "sweep_interval_s): a vehicle parked overnight resumes its upload, while an abandoned "
        "one holds its quota a day, not a week",
    )
    sweep_interval_s: float = Field(
        600.0, gt=0, description="how often the running service sweeps abandoned uploads"
    )
    max_uploads_per_vehicle: int = Field(
        4,
        ge=1,
        description="open (uncommitted) uploads of one vehicle at once: its uploader sends one "
        "log at a time, so a few cover logs it set aside part-sent",
    )
    max_vehicle_staged_bytes: int = Field(
        8 * GiB,
        ge=1,
        description="log sizes one vehicle's open uploads may claim together (two logs of "
        "max_log_bytes); at least max_log_bytes",
    )
    max_staged_bytes: int = Field(
        128 * GiB,
        ge=1,
        description="log sizes all open uploads may claim together (16 vehicles at their "
        "quota); at least max_vehicle_staged_bytes",
    )
    staging_min_free_bytes: int = Field(
        2 * GiB,
        ge=0,
        description="free space kept on the staging file system beyond what open uploads may "
        "still write (the catalog, the replay guard and the logs of the host go on)",
    )
    staging_store: bool = Field(
        False,
        description="keep uploads in progress in the object store (chunk objects under "
        "staging/), not in staging_dir: any number of ingest replicas on one store and catalog "
        "then take any chunk of any upload, and a replica's death loses nothing; each replica "
        "still needs its own staging_dir (its replay guard, the logs assembled at commit)",
    )
    workers: int = Field(8, ge=1, description="chunk requests handled at once (I/O bound)")
    commit_workers: int = Field(2, ge=1)
    group_commit: bool = Field(
        True, description="chunks written together share their fdatasync calls (same durability)"
    )
    prefix_hash: bool = Field(
        False,
        description="hash each upload's gap-free prefix in the background while chunks arrive "
        "(the commit then hashes only the tail); measured +0.8 ms ingest CPU per 1 MiB chunk "
        "during the upload, the CPU-bound phase, to spare the commit's whole-log hash, which "
        "already runs in a thread beside validation: on for hosts idle during uploads",
    )
    fed_max_update_bytes: int = Field(
        8 * MiB, ge=1, description="largest federated weight update (safetensors) accepted"
    )
    reply_key: Path | None = Field(
        None,
        description="private key signing every reply (visc ingest keygen; vehicles trust "
        "KEY.pub as edge.ingest_keys); None = DATA_DIR/keys/ingest.key, made on first start",
    )
    max_commit_attempts: int = Field(
        3,
        ge=1,
        description="commits of one upload that may fail internally or never finish (a poison "
        "log) before the next one quarantines it unread",
    )
    metrics_port: int | None = Field(9464, ge=0, le=65535, description="None = no endpoint")
    metrics_host: str = "127.0.0.1"
    labeler_version: str = Field(
        DEFAULT_LABELER_VERSION, description="the labeler version of the jobs a stored log queues"
    )
    router: bool = Field(False, description="embed a Zenoh router listening on zenoh.listen")
    replica_id: str | None = Field(
        None,
        description="this replica's id in its per-replica keys and liveliness token (an id: "
        "1-64 letters, digits, '_', '-', inner '.'); set it to the pod or service name so "
        "logs and metrics name the replica; None = a random one per start. Two running "
        "replicas must never share one",
    )
    validation: ValidationSettings = Field(default_factory=ValidationSettings)

    @field_validator("replica_id")
    @classmethod
    def _replica_id_is_an_id(cls, value: str | None) -> str | None:
        if value is None:
            return None
        try:
            return validate_id(value, "ingest.replica_id")
        except InvalidInputError as err:
            raise ValueError(str(err)) from err

    @model_validator(mode="after")
    def _quotas_hold_a_log(self) -> IngestSection:
        if self.max_vehicle_staged_bytes < self.max_log_bytes:
            raise ValueError(
                f"max_vehicle_staged_bytes {self.max_vehicle_staged_bytes} is below "
                f"max_log_bytes {self.max_log_bytes}: a log at the limit could never upload"
            )
        if self.max_staged_bytes < self.max_vehicle_staged_bytes:
            raise ValueError(
                f"max_staged_bytes {self.max_staged_bytes} is below max_vehicle_staged_bytes "
                f"{self.max_vehicle_staged_bytes}"
            )
        return self


class IngestSettings(Settings):
    """Settings of ``visc ingest`` and ``visc vehicle``."""

    ingest: IngestSection = Field(default_factory=IngestSection)
    topics: TopicNames = Field(default_factory=TopicNames)

    @model_validator(mode="after")
    def _derive_staging(self) -> IngestSettings:
        if self.ingest.staging_dir is None:
            self.ingest.staging_dir = self.data_dir.expanduser() / "ingest"
        return self

    @model_validator(mode="after")
    def _payloads_fit_one_zenoh_message(self) -> IngestSettings:
        """A chunk or a federated update bigger than the largest message Zenoh reassembles would
        be dropped unread by the session, which a vehicle sees only as timeouts."""
        largest = max(self.ingest.max_chunk_bytes, self.ingest.fed_max_update_bytes)
        if largest + REQUEST_HEADROOM_BYTES > self.zenoh.max_message_bytes:
            raise ValueError(
                f"zenoh.max_message_bytes ({self.zenoh.max_message_bytes}) must hold the largest "
                f"payload ingest accepts ({largest} bytes: max_chunk_bytes "
                f"{self.ingest.max_chunk_bytes}, fed_max_update_bytes "
                f"{self.ingest.fed_max_update_bytes}) plus {REQUEST_HEADROOM_BYTES} bytes of "
                "request fields; raise zenoh.max_message_bytes or lower the payload limit"
            )
        return self

    @property
    def staging_dir(self) -> Path:
        """Where chunks wait for their commit (always set after validation)."""
        assert self.ingest.staging_dir is not None  # set by _derive_staging
        return self.ingest.staging_dir
