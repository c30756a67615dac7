"""The ingest signs every reply and says in each error whether a retry can help."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import zenoh

from ingest.errors import (
    ChunkCorruptError,
    ChunkSizeError,
    ConflictError,
    IncompleteUploadError,
    LogHashError,
    SizeLimitError,
    StagingBusyError,
)
from ingest.replies import retryable
from ingest.service import IngestService
from shared.catalog import CatalogUnavailableError
from shared.errors import InvalidInputError, RefusedError
from shared.protocol import (
    ProtocolInputError,
    ReplayError,
    SignatureError,
    UnknownVehicleError,
    chunk_fields,
    load_private_key,
    public_key_of,
)
from shared.protocol.replies import key_id, verify_error_reply, verify_ok_reply
from shared.store import StoreUnavailableError
from shared.transport import encode_json, ingest_chunk_key, ingest_commit_key, ingest_status_key
from shared.transport.messages import encode_attachment
from tests.ingest.client import upload_ref
from tests.ingest.conftest import Fleet


@pytest.mark.parametrize(
    ("error", "expected"),
    [
        (SizeLimitError("over"), False),
        (ConflictError("another sha256"), False),
        (LogHashError("chunks make another log"), False),
        (ChunkSizeError("wrong size"), False),
        (ProtocolInputError("malformed"), False),
        (InvalidInputError("bad"), False),
        (ChunkCorruptError("bytes changed on the way"), True),
        (IncompleteUploadError("chunks missing"), True),
        (StagingBusyError("held"), True),
        (StoreUnavailableError("down"), True),
        (CatalogUnavailableError("down"), True),
        (SignatureError("bad signature"), True),
        (ReplayError("seen"), True),
        (UnknownVehicleError("disabled"), True),
        (RefusedError("a quota, say"), True),
        (MemoryError(), True),
        (RuntimeError("a bug"), True),
    ],
)
def test_each_error_is_retryable_or_permanent(error: BaseException, expected: bool) -> None:
    assert retryable(error) is expected


def raw_query(session: zenoh.Session, key: str, payload: bytes, attachment: bytes | None) -> list:
    """Every reply to one query, unparsed: (ok?, payload, attachment)."""
    out = []
    for reply in session.get(key, payload=payload, attachment=attachment, timeout=20):
        if reply.ok is not None:
            seal = reply.ok.attachment
            out.append((True, reply.ok.payload.to_bytes(), seal.to_bytes() if seal else None))
        elif reply.err is not None:
            out.append((False, reply.err.payload.to_bytes(), None))
    return out


def test_every_reply_of_the_ingest_is_sealed_for_its_request(fleet: Fleet, good_log: Path) -> None:
    signer, trusted = fleet.signer("car-a"), fleet.ingest_keys
    ref = upload_ref(good_log, 1 << 20)
    data = good_log.read_bytes()
    status_key = ingest_status_key("car-a", "log-1")
    chunk_key = ingest_chunk_key("car-a", "log-1", 0)
    commit_key = ingest_commit_key("car-a", "log-1")
    commit_body = encode_json({"v": 1, **ref.to_fields(), "n_chunks": 1, "metadata": {}})
    for key, payload, fields in (
        (status_key, b"", ref.to_fields()),
        (chunk_key, data, chunk_fields(ref, data)),
        (commit_key, commit_body, ref.to_fields()),
        (commit_key, commit_body, ref.to_fields()),  # a duplicate: sealed too
    ):
        attachment = encode_attachment(signer.attachment(key, payload, fields))
        [(ok, body, seal)] = raw_query(fleet.session, key, payload, attachment)
        assert ok, body
        verify_ok_reply(trusted, key, attachment, body, seal)


def test_an_error_reply_is_sealed_and_says_whether_to_retry(fleet: Fleet, good_log: Path) -> None:
    signer, trusted = fleet.signer("car-a"), fleet.ingest_keys
    big = upload_ref(good_log, 1 << 20)
    over = type(big)(big.log_sha256, fleet.settings.ingest.max_log_bytes + 1, big.chunk_size)
    for ref, expected in ((over, False), (big, True)):  # over the limit; incomplete upload
        key = ingest_commit_key("car-a", "log-2")
        body = encode_json({"v": 1, **ref.to_fields(), "n_chunks": ref.n_chunks, "metadata": {}})
        attachment = encode_attachment(signer.attachment(key, body, ref.to_fields()))
        [(ok, reply, _)] = raw_query(fleet.session, key, body, attachment)
        assert not ok
        digest = hashlib.sha256(body).hexdigest()
        doc = verify_error_reply(trusted, key, attachment, digest, reply)
        assert doc["code"] == "refused"
        assert doc["retryable"] is expected
    # an unsigned request gets a sealed refusal too (bound to what was sent: nothing)
    [(ok, reply, _)] = raw_query(fleet.session, ingest_status_key("car-a", "x"), b"", None)
    assert not ok
    empty = hashlib.sha256(b"").hexdigest()
    doc = verify_error_reply(trusted, ingest_status_key("car-a", "x"), None, empty, reply)
    assert (doc["code"], doc["retryable"]) == ("refused", True)


def test_the_default_reply_key_is_made_once_and_kept_across_restarts(fleet: Fleet) -> None:
    path = fleet.settings.data_dir / "keys" / "ingest.key"
    public = public_key_of(load_private_key(path))
    assert (path.with_name("ingest.key.pub")).read_text().strip() == public.hex()
    assert fleet.service.replies.signer.kid == key_id(public)
    fleet.service.close()
    restarted = IngestService(fleet.settings, fleet.store, fleet.catalog)
    try:
        assert restarted.replies.signer.public_key == public
    finally:
        restarted.close()
