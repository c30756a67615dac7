"""A tiny ingest service speaking upload protocol v1 over real Zenoh, for the uploader tests.

It verifies each request's signature with the vehicle's public key, checks chunk sizes and
hashes, keeps chunks in memory and, on commit, assembles the object and checks its sha256. Its
replies are sealed as the real ingest's are (:class:`ingest.replies.IngestReplies`, with
``reply_signer``). Knobs let a test hold requests (to see the window), drop replies (timeouts)
or refuse logs.
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from ingest.replies import IngestReplies
from shared.errors import InvalidInputError, RefusedError
from shared.protocol import (
    ChunkAck,
    ChunkHeader,
    CommitReply,
    CommitRequest,
    StatusReply,
    UploadRef,
    expected_chunk_size,
    ranges,
    verify_request,
)
from shared.protocol.replies import ReplySigner
from shared.transport.keys import (
    INGEST_CHUNK_SELECTOR,
    INGEST_COMMIT_SELECTOR,
    INGEST_STATUS_SELECTOR,
    parse_ingest_key,
)
from shared.transport.messages import decode_attachment, decode_json, encode_json
from shared.transport.rpc import Service, serve


@dataclass
class Upload:
    ref: UploadRef
    chunks: dict[int, bytes] = field(default_factory=dict)


@dataclass
class FakeIngest:
    session: zenoh.Session
    public_keys: dict[str, bytes]
    reply_signer: ReplySigner
    chunk_delay_s: float = 0.0
    drop_chunks: set[int] = field(default_factory=set)  # indexes whose replies are never sent
    invalid_logs: set[str] = field(default_factory=set)
    busy_logs: set[str] = field(default_factory=set)  # commits refused for now (retryable)
    uploads: dict[tuple[str, str, str], Upload] = field(default_factory=dict)
    objects: dict[str, bytes] = field(default_factory=dict)
    chunk_requests: list[tuple[str, int]] = field(default_factory=list)
    commits: int = 0
    in_flight: int = 0
    max_in_flight: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _release: threading.Event = field(default_factory=threading.Event)
    _services: list[Service] = field(default_factory=list)

    def start(self) -> FakeIngest:
        for selector, handler in (
            (INGEST_CHUNK_SELECTOR, self._chunk),
            (INGEST_STATUS_SELECTOR, self._status),
            (INGEST_COMMIT_SELECTOR, self._commit),
        ):
            sealer = IngestReplies(self.reply_signer)
            self._services.append(serve(self.session, selector, handler, workers=16, sealer=sealer))
        return self

    def close(self) -> None:
        self._release.set()
        for s in self._services:
            s.close()

    def _auth(self, key: str, payload: bytes, attachment: bytes | None) -> dict[str, Any]:
        fields = decode_attachment(attachment)
        vehicle = parse_ingest_key(key).vehicle
        public = self.public_keys.get(vehicle)
        if public is None:
            raise RefusedError(f"{key}: unknown vehicle {vehicle}")
        verify_request(public, key, payload, fields)
        return fields

    @staticmethod
    def object_key(vehicle: str, log: str) -> str:
        return f"logs/{vehicle}/{log}.mcap"

    def _upload(self, key: str, ref: UploadRef) -> tuple[str, str, Upload]:
        parsed = parse_ingest_key(key)
        vehicle, log = parsed.vehicle, parsed.log
        with self._lock:
            upload = self.uploads.setdefault((vehicle, log, ref.log_sha256), Upload(ref))
        return vehicle, log, upload

    def _chunk(self, key: str, payload: bytes, attachment: bytes | None) -> bytes:
        header = ChunkHeader.from_fields(self._auth(key, payload, attachment))
        index = parse_ingest_key(key).index
        assert index is not None
        _vehicle, log, upload = self._upload(key, header.ref)
        with self._lock:
            self.chunk_requests.append((log, index))
            self.in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self.in_flight)
        try:
            if self.chunk_delay_s:
                time.sleep(self.chunk_delay_s)
            if index in self.drop_chunks:
                self._release.wait(30)  # answer too late: the client has timed out
            if len(payload) != expected_chunk_size(
                header.ref.log_size, header.ref.chunk_size, index
            ):
                raise InvalidInputError(f"{key}: wrong chunk size {len(payload)}")
            if hashlib.sha256(payload).hexdigest() != header.chunk_sha256:
                raise InvalidInputError(f"{key}: chunk sha256 mismatch")
            with self._lock:
                stored = index not in upload.chunks
                upload.chunks[index] = payload
            return encode_json(ChunkAck(index, stored).to_json())
        finally:
            with self._lock:
                self.in_flight -= 1

    def _status(self, key: str, payload: bytes, attachment: bytes | None) -> bytes:
        ref = UploadRef.from_fields(self._auth(key, payload, attachment))
        vehicle, log, upload = self._upload(key, ref)
        okey = self.object_key(vehicle, log)
        if okey in self.objects:
            return encode_json(StatusReply("committed", ref.n_chunks, (), okey).to_json())
        have = tuple((a, b) for a, b in ranges(upload.chunks))
        reply = StatusReply("partial" if have else "unknown", ref.n_chunks, have)
        return encode_json(reply.to_json())

    def _commit(self, key: str, payload: bytes, attachment: bytes | None) -> bytes:
        self._auth(key, payload, attachment)
        body = CommitRequest.from_json(decode_json(payload))
        vehicle, log, upload = self._upload(key, body.ref)
        if log in self.invalid_logs:
            raise InvalidInputError(f"{key}: refused by the test")
        if log in self.busy_logs:
            raise RefusedError(f"{key}: over a quota for now, by the test")
        okey = self.object_key(vehicle, log)
        with self._lock:
            self.commits += 1
            if okey in self.objects:
                return encode_json(CommitReply("committed", okey, (), True).to_json())
            missing = [i for i in range(body.n_chunks) if i not in upload.chunks]
            if missing:
                raise InvalidInputError(f"{key}: chunks {missing[:5]} missing")
            data = b"".join(upload.chunks[i] for i in range(body.n_chunks))
            if hashlib.sha256(data).hexdigest() != body.ref.log_sha256:
                return encode_json(CommitReply("quarantined", okey, ("sha256",)).to_json())
            self.objects[okey] = data
        return encode_json(CommitReply("committed", okey).to_json())
