"""The upload protocol's message records (version :data:`PROTOCOL_VERSION`).

A vehicle uploads one log as numbered chunks, asks what the server holds, and commits. All three
requests go to the keys of :mod:`shared.transport.keys`:

==============================================  =================================================
key                                             request
==============================================  =================================================
``visc/v1/ingest/{vehicle}/{log}/chunk/{i}``    payload = the raw bytes of chunk ``i``
``visc/v1/ingest/{vehicle}/{log}/status``       empty payload
``visc/v1/ingest/{vehicle}/{log}/commit``       payload = JSON :class:`CommitRequest`
==============================================  =================================================

Every request carries a JSON attachment: the auth fields of :mod:`shared.protocol.signing`
(``v``, ``vehicle``, ``ts_ns``, ``nonce``, ``sig``) plus the request's own fields:

* chunk (:class:`ChunkHeader`): ``log_sha256`` (hex sha256 of the whole log), ``log_size``
  (bytes of the whole log), ``chunk_size`` (the nominal chunk size: every chunk but the last has
  exactly this many bytes, the last has the rest, ``n_chunks = ceil(log_size / chunk_size)``),
  ``chunk_sha256`` (hex sha256 of this chunk's bytes);
* status (:class:`UploadRef`): ``log_sha256``, ``log_size``, ``chunk_size``;
* commit: no fields are needed (the payload, covered by the signature, carries them); a client
  may repeat the status fields, and the server refuses a ``log_sha256`` that differs from the
  payload's.

Replies are JSON documents (errors are ``{"code", "message"}`` replies of
:func:`shared.transport.rpc.serve`):

* chunk -> :class:`ChunkAck` ``{"ok": true, "index": i, "stored": bool}``, sent only once the
  chunk is durably stored; ``stored`` is false when the server already held this chunk (same
  hash) or the log is already committed with this ``log_sha256``;
* status -> :class:`StatusReply` ``{"state", "have", "n_chunks", "object_key", "reasons"}``:
  ``state`` is ``unknown`` (nothing held), ``partial`` (some chunks held), ``committed`` or
  ``quarantined``; ``have`` lists half-open ``[start, end)`` ranges of chunk indexes held;
  ``object_key`` is set once committed or quarantined; ``reasons`` lists validation failures;
* commit -> :class:`CommitReply` ``{"state", "object_key", "reasons", "duplicate"}``; ``state``
  is ``committed`` or ``quarantined``; ``duplicate`` is true when the log was already committed
  with this sha256 (the reply then describes the existing log).

The commit payload (:class:`CommitRequest`) is ``{"v": 1, "log_sha256", "log_size",
"chunk_size", "n_chunks", "metadata": {str: str}}``.

Every integer field has an explicit range, checked when a record is read: ``log_size`` in
``1..``:data:`MAX_LOG_SIZE`, ``chunk_size`` in ``1..``:data:`MAX_CHUNK_SIZE`, at most
:data:`MAX_CHUNKS` chunks (so ``n_chunks``, an ack's ``index`` and a status's ``have`` ranges
are bounded too; ``have`` must be sorted, disjoint and inside the upload). The JSON itself is
bounded before it is parsed (:mod:`shared.bounded_json`).

Error replies (``{"code", "message"}``), and what an agent does about them:

* ``refused``: authentication (bad or missing signature, replay, stale timestamp, unknown or
  disabled vehicle, another vehicle's key path), a size limit, a chunk that conflicts with the
  one held at its index, a log id already registered with another sha256 (upload under a new
  log id), a commit before every chunk arrived (ask status, send the rest, commit again);
* ``invalid``: a malformed request or key (bad ids, index out of range, wrong chunk size), a
  chunk whose bytes do not hash to ``chunk_sha256`` (resend it), chunks that do not make the
  claimed ``log_sha256`` at commit (the server drops them: upload the log again);
* ``unavailable`` / no reply: retry the same request, signed afresh (same chunk bytes, same
  commit): every request is idempotent.

A log that fails validation is not an error: the commit replies ``quarantined`` with the
reasons, and a repeated commit says so again (``duplicate``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Final, Literal

from shared.ids import validate_sha256
from shared.protocol.errors import ProtocolInputError

PROTOCOL_VERSION: Final = 1

UploadState = Literal["unknown", "partial", "committed", "quarantined"]
CommitState = Literal["committed", "quarantined"]
UPLOAD_STATES: Final = ("unknown", "partial", "committed", "quarantined")

#: Largest metadata document a commit may carry (keys and values together, in characters).
MAX_METADATA_CHARS: Final = 16_384
#: Largest log the protocol can describe (1 TiB); the ingest service's own limit is lower.
MAX_LOG_SIZE: Final = 1 << 40
#: Largest nominal chunk the protocol can describe (1 GiB); the service's own limit is lower.
MAX_CHUNK_SIZE: Final = 1 << 30
#: Most chunks one upload may have: bounds every per-chunk list either side builds (1 MiB
#: chunks, the edge's default, make 4,096 of a 4 GiB log).
MAX_CHUNKS: Final = 1 << 20


def _int(fields: Mapping[str, Any], name: str, minimum: int, maximum: int, what: str) -> int:
    value = fields.get(name)
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise ProtocolInputError(
            f"{what}: field {name!r} must be an integer in {minimum}..{maximum}"
        )
    return value


def _strings(doc: Mapping[str, Any], name: str, what: str) -> tuple[str, ...]:
    value = doc.get(name, [])
    if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
        raise ProtocolInputError(f"{what}: {name!r} must be a list of strings")
    return tuple(value)


def _sha(fields: Mapping[str, Any], name: str, what: str) -> str:
    value = fields.get(name)
    if not isinstance(value, str):
        raise ProtocolInputError(f"{what}: field {name!r} must be a hex sha256")
    try:
        return validate_sha256(value)
    except Exception as err:
        raise ProtocolInputError(f"{what}: field {name!r}: {err}") from err


def chunk_count(log_size: int, chunk_size: int) -> int:
    """How many chunks a log of ``log_size`` bytes has at nominal ``chunk_size``."""
    return -(-log_size // chunk_size)  # in integers: exact at any size, never a float overflow


def expected_chunk_size(log_size: int, chunk_size: int, index: int) -> int:
    """The exact byte count of chunk ``index`` (every chunk is full but the last)."""
    n = chunk_count(log_size, chunk_size)
    if not 0 <= index < n:
        raise ProtocolInputError(
            f"chunk index {index} is outside 0..{n - 1} for a log of {log_size} bytes "
            f"in chunks of {chunk_size}"
        )
    return chunk_size if index < n - 1 else log_size - chunk_size * (n - 1)


@dataclass(frozen=True)
class UploadRef:
    """Which upload a request is about: the whole log's hash and size, and the chunking."""

    log_sha256: str
    log_size: int
    chunk_size: int

    @property
    def n_chunks(self) -> int:
        return chunk_count(self.log_size, self.chunk_size)

    def to_fields(self) -> dict[str, Any]:
        return {
            "log_sha256": self.log_sha256,
            "log_size": self.log_size,
            "chunk_size": self.chunk_size,
        }

    @classmethod
    def from_fields(cls, fields: Mapping[str, Any], what: str = "request") -> UploadRef:
        ref = cls(
            _sha(fields, "log_sha256", what),
            _int(fields, "log_size", 1, MAX_LOG_SIZE, what),
            _int(fields, "chunk_size", 1, MAX_CHUNK_SIZE, what),
        )
        if ref.n_chunks > MAX_CHUNKS:
            raise ProtocolInputError(
                f"{what}: log_size {ref.log_size} in chunks of {ref.chunk_size} makes "
                f"{ref.n_chunks} chunks, over the limit of {MAX_CHUNKS}; use larger chunks"
            )
        return ref


@dataclass(frozen=True)
class ChunkHeader:
    """The attachment fields of a chunk request, beside the auth fields."""

    ref: UploadRef
    chunk_sha256: str

    def to_fields(self) -> dict[str, Any]:
        return {**self.ref.to_fields(), "chunk_sha256": self.chunk_sha256}

    @classmethod
    def from_fields(cls, fields: Mapping[str, Any], what: str = "chunk request") -> ChunkHeader:
        return cls(UploadRef.from_fields(fields, what), _sha(fields, "chunk_sha256", what))


@dataclass(frozen=True)
class CommitRequest:
    """The payload of a commit: the upload, its chunk count, and the vehicle's metadata."""

    ref: UploadRef
    n_chunks: int
    metadata: Mapping[str, str] = field(default_factory=dict)
    v: int = PROTOCOL_VERSION

    def to_json(self) -> dict[str, Any]:
        return {
            "v": self.v,
            **self.ref.to_fields(),
            "n_chunks": self.n_chunks,
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_json(cls, doc: Any, what: str = "commit request") -> CommitRequest:
        if not isinstance(doc, dict):
            raise ProtocolInputError(f"{what}: expected a JSON object")
        version = doc.get("v", PROTOCOL_VERSION)
        if version != PROTOCOL_VERSION:
            raise ProtocolInputError(f"{what}: protocol version {version!r} is not supported")
        ref = UploadRef.from_fields(doc, what)
        n = _int(doc, "n_chunks", 1, MAX_CHUNKS, what)
        if n != ref.n_chunks:
            raise ProtocolInputError(
                f"{what}: n_chunks {n} does not match log_size {ref.log_size} in chunks of "
                f"{ref.chunk_size} ({ref.n_chunks})"
            )
        metadata = doc.get("metadata", {})
        if not isinstance(metadata, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in metadata.items()
        ):
            raise ProtocolInputError(f"{what}: metadata must be an object of strings")
        if sum(len(k) + len(v) for k, v in metadata.items()) > MAX_METADATA_CHARS:
            raise ProtocolInputError(f"{what}: metadata is over {MAX_METADATA_CHARS} characters")
        return cls(ref, n, dict(metadata))


@dataclass(frozen=True)
class ChunkAck:
    """The reply to a chunk: ``stored`` is False for a duplicate."""

    index: int
    stored: bool
    ok: bool = True

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "index": self.index, "stored": self.stored}

    @classmethod
    def from_json(cls, doc: Any) -> ChunkAck:
        if not isinstance(doc, dict) or doc.get("ok") is not True:
            raise ProtocolInputError(f"chunk reply: expected {{'ok': true, ...}}, got {doc!r:.200}")
        stored = doc.get("stored")
        if not isinstance(stored, bool):
            raise ProtocolInputError("chunk reply: 'stored' must be true or false")
        return cls(_int(doc, "index", 0, MAX_CHUNKS - 1, "chunk reply"), stored)


def ranges(indexes: Iterable[int]) -> list[list[int]]:
    """Indexes as sorted half-open ``[start, end)`` ranges: [0, 1, 2, 5] -> [[0, 3], [5, 6]]."""
    out: list[list[int]] = []
    for i in sorted(set(indexes)):
        if out and out[-1][1] == i:
            out[-1][1] = i + 1
        else:
            out.append([i, i + 1])
    return out


def expand(have: Iterable[Iterable[int]]) -> set[int]:
    """The indexes of half-open ranges (the inverse of :func:`ranges`)."""
    out: set[int] = set()
    for pair in have:
        start, end = pair
        out.update(range(int(start), int(end)))
    return out


@dataclass(frozen=True)
class StatusReply:
    """What the server holds of one upload."""

    state: UploadState
    n_chunks: int
    have: tuple[tuple[int, int], ...] = ()
    object_key: str | None = None
    reasons: tuple[str, ...] = ()

    def held(self) -> set[int]:
        """The chunk indexes held."""
        return expand(self.have)

    def missing(self) -> list[int]:
        """The chunk indexes still to send (none once committed or quarantined)."""
        if self.state in ("committed", "quarantined"):
            return []
        held = self.held()
        return [i for i in range(self.n_chunks) if i not in held]

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "state": self.state,
            "have": [list(r) for r in self.have],
            "n_chunks": self.n_chunks,
        }
        if self.object_key is not None:
            doc["object_key"] = self.object_key
        if self.reasons:
            doc["reasons"] = list(self.reasons)
        return doc

    @classmethod
    def from_json(cls, doc: Any) -> StatusReply:
        if not isinstance(doc, dict) or doc.get("state") not in UPLOAD_STATES:
            raise ProtocolInputError(f"status reply: unexpected document {doc!r:.200}")
        n = _int(doc, "n_chunks", 0, MAX_CHUNKS, "status reply")
        have = doc.get("have", [])
        if not isinstance(have, list) or not all(
            isinstance(r, list)
            and len(r) == 2
            and all(isinstance(x, int) and not isinstance(x, bool) for x in r)
            for r in have
        ):
            raise ProtocolInputError("status reply: 'have' must be a list of [start, end) pairs")
        end = 0
        for start, stop in have:  # sorted, disjoint, inside the upload: at most n indexes
            if not end <= start < stop <= n:
                raise ProtocolInputError(
                    f"status reply: 'have' must hold sorted, disjoint ranges inside 0..{n}"
                )
            end = stop
        key = doc.get("object_key")
        if key is not None and not isinstance(key, str):
            raise ProtocolInputError("status reply: 'object_key' must be a string")
        return cls(
            doc["state"],
            n,
            tuple((r[0], r[1]) for r in have),
            key,
            _strings(doc, "reasons", "status reply"),
        )


@dataclass(frozen=True)
class CommitReply:
    """The reply to a commit."""

    state: CommitState
    object_key: str
    reasons: tuple[str, ...] = ()
    duplicate: bool = False

    def to_json(self) -> dict[str, Any]:
        return {
            "state": self.state,
            "object_key": self.object_key,
            "reasons": list(self.reasons),
            "duplicate": self.duplicate,
        }

    @classmethod
    def from_json(cls, doc: Any) -> CommitReply:
        if not isinstance(doc, dict) or doc.get("state") not in ("committed", "quarantined"):
            raise ProtocolInputError(f"commit reply: unexpected document {doc!r:.200}")
        key = doc.get("object_key")
        if not isinstance(key, str):
            raise ProtocolInputError("commit reply: 'object_key' must be a string")
        duplicate = doc.get("duplicate", False)
        if not isinstance(duplicate, bool):
            raise ProtocolInputError("commit reply: 'duplicate' must be true or false")
        return cls(doc["state"], key, _strings(doc, "reasons", "commit reply"), duplicate)
