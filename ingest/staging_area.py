"""What the service needs of a staging area: the local directory or the object store.

:class:`~ingest.staging.Staging` keeps uploads on this process's disk (one process per
directory); :class:`~ingest.store_staging.StoreStaging` keeps them in the object store, so any
number of ingest replicas can take any chunk of any upload (``ingest.staging_store``).
"""

from __future__ import annotations

from typing import Protocol

from ingest.quota import StagingQuota
from ingest.staging import Sealed


class StagingArea(Protocol):
    """Durable chunks of uploads in progress, until their commit."""

    #: The open uploads counted in this process (None: bounds checked elsewhere, or none).
    quota: StagingQuota | None

    def write_chunk(
        self,
        vehicle: str,
        log: str,
        log_sha256: str,
        index: int,
        data: bytes,
        sha256: str,
        *,
        chunk_size: int,
        log_size: int | None = None,
    ) -> bool:
        """Store a chunk durably (return only then); False when it was already held."""
        ...

    def held(self, vehicle: str, log: str, log_sha256: str, chunk_size: int) -> list[int]:
        """The indexes of the chunks held for one upload with ``chunk_size``, sorted."""
        ...

    def seal(self, vehicle: str, log: str, log_sha256: str) -> Sealed:
        """The upload's bytes as one local file, closed to chunk writes, for its commit."""
        ...

    def log_sha256(self, vehicle: str, log: str, log_sha256: str, size: int) -> str | None:
        """The sha256 of the sealed file's first ``size`` bytes (None: a gap before it)."""
        ...

    def unseal(self, vehicle: str, log: str, log_sha256: str) -> None:
        """Undo :meth:`seal` (a commit that failed before storing)."""
        ...

    def remove_upload(self, vehicle: str, log: str, log_sha256: str) -> None:
        """Drop one upload (idempotent)."""
        ...

    def sweep_abandoned(self, older_than_s: float, now: float | None = None) -> int:
        """Drop uploads no chunk arrived for in ``older_than_s`` seconds; how many."""
        ...

    def sweep_temporary(self) -> int:
        """Remove what a crash left behind; how many."""
        ...

    def close(self) -> None:
        """Release what the area holds (idempotent)."""
        ...
