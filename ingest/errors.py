"""Errors of the ingest service; each maps to a reply code through its ``shared.errors`` base.

``invalid``: the request's content is wrong (a chunk that does not hash to its claim, a whole
log that does not hash to its claim, a chunk of the wrong size); ``refused``: the request is
understood but not allowed (over a size limit, a chunk or log conflicting with what is held,
a commit before all chunks arrived); ``unavailable``: try again later (staging full, another
process holds the staging directory, the round's base weights unreadable).
"""

from __future__ import annotations

from shared.errors import InvalidInputError, RefusedError, UnavailableError, VISCError


class IngestError(VISCError):
    """Base class of the ingest service's errors."""


class ChunkCorruptError(IngestError, InvalidInputError):
    """A chunk's bytes do not hash to the ``chunk_sha256`` it was sent with."""


class ChunkSizeError(IngestError, InvalidInputError):
    """A chunk is not the size its index and the upload's chunking call for."""


class LogHashError(IngestError, InvalidInputError):
    """The assembled log does not hash to the ``log_sha256`` of the upload."""


class SizeLimitError(IngestError, RefusedError):
    """A chunk or a log is over the service's size limit."""


class ConflictError(IngestError, RefusedError):
    """The request conflicts with what is held (another chunk at the index, another log)."""


class UploadsOffError(IngestError, RefusedError):
    """A log upload (chunk, status or commit) from a vehicle in the no-upload fleet mode: its
    logs are never taken, so the vehicle must not send them again (not retryable)."""


class IncompleteUploadError(IngestError, RefusedError):
    """A commit before every chunk arrived; the message lists what is missing."""


class StagingBusyError(IngestError, UnavailableError):
    """The staging directory is held by another ingest process."""


class StagingQuotaError(IngestError, UnavailableError):
    """A new upload over a staging quota (:mod:`ingest.quota`): busy, the vehicle retries later.

    Attributes:
        bound: which bound refused it (``vehicle_uploads``, ``vehicle_bytes``, ``total_bytes``,
            ``disk``).
    """

    def __init__(self, bound: str, message: str) -> None:
        super().__init__(message)
        self.bound = bound


class UploadSweptError(IngestError, UnavailableError):
    """A chunk of an upload swept as abandoned while the chunk arrived: ask status, resend."""


class StagedUploadGoneError(IngestError, UnavailableError):
    """A staged upload's chunks vanished from the store during its commit (another replica
    committed it, or a sweep dropped it): ask status, then commit again."""


class UpdateHashError(IngestError, InvalidInputError):
    """A federated update's bytes do not hash to the ``sha256`` they were sent with."""


class UnknownRoundError(IngestError, RefusedError):
    """A federated update to a round the catalog does not have (or holds no spec for)."""


class TooFewPairsError(IngestError, RefusedError):
    """A federated update trained on fewer radar frame pairs than the round's ``min_pairs``."""


class TooManyPairsError(IngestError, RefusedError):
    """A federated update claims more radar frame pairs than the round's ``max_pairs``."""


class UnknownShardLogError(IngestError, RefusedError):
    """A federated update names a label shard of a log the catalog does not hold for the
    vehicle, when the vehicle uploads its logs (so the catalog should hold every one)."""


class BaseModelError(IngestError, UnavailableError):
    """The round's base weights cannot be read from the store, or are not the spec's."""
