"""How the ingest answers: every reply sealed with its key, every error marked retryable or not.

The seal (:mod:`shared.protocol.replies`) lets a vehicle tell the ingest's replies from a forger's.
``retryable`` in an error reply tells it whether the same request can succeed later:

* **permanent** (``false``): the upload itself is wrong and sending it again gives the same
  answer: over a size limit (:class:`~ingest.errors.SizeLimitError`), a log id already registered
  with another sha256 or another chunk held at an index (:class:`~ingest.errors.ConflictError`),
  chunks that do not make the claimed log (:class:`~ingest.errors.LogHashError`), a chunk of the
  wrong size, a malformed request (other ``invalid`` errors), a federated update the round will
  not take, a log from a vehicle in the no-upload fleet mode
  (:class:`~ingest.errors.UploadsOffError`). The vehicle stops uploading that log (its spool
  state says why).
* **retryable** (``true``): everything else: the store or catalog unavailable, an upload not
  complete yet, a chunk corrupted on its way (resend it), authentication (a vehicle's
  provisioning is the operator's to fix, not the log's), and an unexpected ``internal`` error,
  which the ingest itself turns into a quarantine once it repeats (``ingest.max_commit_attempts``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from ingest.errors import ChunkCorruptError, UpdateHashError
from shared.errors import ConfigError, InvalidInputError, RefusedError, VISCError
from shared.protocol import AuthError, KeyFileError, load_private_key
from shared.protocol.replies import ReplySigner
from shared.releases import write_signing_key

#: Refusals that sending the same request again cannot change (by class name: some live in
#: shared.catalog and shared.federated, which this module need not import).
_PERMANENT_REFUSALS: Final = frozenset(
    {
        "SizeLimitError",
        "ConflictError",
        "PoisonUploadError",
        "UpdateConflictError",
        "UnknownRoundError",
        "RoundClosedError",
        "TooFewPairsError",
        "TooManyPairsError",
        "UnknownShardLogError",
        "UploadsOffError",
    }
)
#: Invalid requests whose cause is the network, not the request: resending fixes them.
_TRANSIENT_INVALID: Final = (ChunkCorruptError, UpdateHashError)


def retryable(err: BaseException) -> bool:
    """Whether the request that failed with ``err`` may succeed if sent again (see above)."""
    if not isinstance(err, VISCError) or isinstance(err, AuthError):
        return True
    names = {cls.__name__ for cls in type(err).__mro__}
    if isinstance(err, RefusedError) and names & _PERMANENT_REFUSALS:
        return False
    return not (isinstance(err, InvalidInputError) and not isinstance(err, _TRANSIENT_INVALID))


class IngestReplies:
    """The ingest's :class:`~shared.transport.rpc.Sealer`: signs each reply for its request."""

    def __init__(self, signer: ReplySigner) -> None:
        self.signer = signer

    def seal_reply(
        self, key: str, payload: bytes, attachment: bytes | None, reply: bytes
    ) -> Mapping[str, Any]:
        return self.signer.seal_ok(key, attachment, reply)

    def seal_error(
        self,
        key: str,
        payload: bytes,
        attachment: bytes | None,
        document: Mapping[str, Any],
        error: BaseException,
    ) -> Mapping[str, Any]:
        extra = {"retryable": retryable(error)}
        seal = self.signer.seal_error(key, payload, attachment, {**document, **extra})
        return {**extra, "seal": seal}


def load_reply_signer(configured: Path | None, default: Path) -> tuple[ReplySigner, bool]:
    """The ingest's reply key: ``configured`` (which must exist), or ``default``, made if missing.

    Returns:
        The signer, and whether the key was made now (its public key is ``PATH.pub``).

    Raises:
        ConfigError: the configured key is missing or unreadable.
    """
    path = configured if configured is not None else default
    created = False
    if configured is None and not default.exists():
        write_signing_key(default)
        created = True
    try:
        return ReplySigner(load_private_key(path)), created
    except KeyFileError as err:
        hint = " (make one with `visc ingest keygen --out KEY`)" if configured is not None else ""
        raise ConfigError(f"ingest.reply_key: {err}{hint}") from err
