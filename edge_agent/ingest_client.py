"""The vehicle's side of the upload protocol (:mod:`shared.protocol`): status, chunk, commit.

Each request is signed afresh (a new timestamp and nonce per attempt), so a retried request is a
new request, never a replay. Retries are the caller's business: a failed request raises, and the
uploader's loop backs off and asks the server's status again.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import zenoh

from edge_agent.state import LogState
from shared.errors import InvalidInputError
from shared.protocol import (
    ChunkAck,
    ChunkHeader,
    CommitReply,
    CommitRequest,
    Signer,
    StatusReply,
    UploadRef,
    signed_request,
)
from shared.transport.keys import ingest_chunk_key, ingest_commit_key, ingest_status_key
from shared.transport.messages import encode_json
from shared.transport.rpc import Reply


class IngestClient:
    """Signed requests to the ingest service for one vehicle."""

    def __init__(self, session: zenoh.Session, signer: Signer, timeout_s: float = 10.0) -> None:
        self.session = session
        self.signer = signer
        self.vehicle = signer.vehicle
        self.timeout_s = timeout_s

    def _request(
        self, key: str, payload: bytes, fields: Mapping[str, Any], sha256: str | None = None
    ) -> Any:
        reply: Reply = signed_request(
            self.session, self.signer, key, payload, fields,
            timeout_s=self.timeout_s, payload_sha256=sha256,
        )  # fmt: skip
        return reply.json()

    @staticmethod
    def ref(state: LogState) -> UploadRef:
        """The upload a log's state describes."""
        return UploadRef(state.sha256, state.size, state.chunk_size)

    def status(self, state: LogState) -> StatusReply:
        """What the server holds of this log."""
        key = ingest_status_key(self.vehicle, state.log)
        return StatusReply.from_json(self._request(key, b"", self.ref(state).to_fields()))

    def chunk(self, state: LogState, index: int, data: bytes) -> bool:
        """Send chunk ``index``; True when the server stored it now (False: it had it)."""
        key = ingest_chunk_key(self.vehicle, state.log, index)
        # One hash per chunk: it is both the claimed chunk_sha256 and what the signature covers.
        digest = hashlib.sha256(data).hexdigest()
        header = ChunkHeader(self.ref(state), digest)
        ack = ChunkAck.from_json(self._request(key, data, header.to_fields(), digest))
        if ack.index != index:
            raise InvalidInputError(f"{key}: the server acked chunk {ack.index}, not {index}")
        return ack.stored

    def commit(self, state: LogState, metadata: Mapping[str, str]) -> CommitReply:
        """Ask the server to assemble, validate and store the log (safe to repeat)."""
        key = ingest_commit_key(self.vehicle, state.log)
        ref = self.ref(state)
        body = CommitRequest(ref, ref.n_chunks, dict(metadata))
        return CommitReply.from_json(
            self._request(key, encode_json(body.to_json()), ref.to_fields())
        )
