"""Reply seals: a reply verifies only with a trusted key, unaltered, for the request it answers."""

from __future__ import annotations

import json
from typing import Any

import pytest

from shared.protocol import (
    ReplySignatureError,
    ReplySigner,
    generate_keypair,
    sign_request,
    trusted_reply_keys,
)
from shared.protocol.replies import error_body, verify_error_reply, verify_ok_reply
from shared.transport.messages import encode_json

KEY = "visc/v1/ingest/car-a/drive-1/status"
BODY = encode_json({"state": "committed", "n_chunks": 3, "have": []})
PAYLOAD_SHA = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"  # of b""


def attachment(now_ns: int = 1_765_000_000_000_000_000) -> bytes:
    """A real signed status request's attachment (a fresh nonce each call)."""
    private, _ = generate_keypair()
    fields = {"log_sha256": "ab" * 32, "log_size": 10, "chunk_size": 4}
    return encode_json(sign_request(private, KEY, b"", vehicle="car-a", now_ns=now_ns,
                                    fields=fields))  # fmt: skip


@pytest.fixture
def signer() -> ReplySigner:
    return ReplySigner(generate_keypair()[0])


def trust(signer: ReplySigner) -> dict[str, bytes]:
    return trusted_reply_keys([signer.public_key])


def test_an_ok_reply_sealed_by_a_trusted_key_for_its_request_verifies(signer: ReplySigner) -> None:
    request = attachment()
    seal = encode_json(signer.seal_ok(KEY, request, BODY))
    verify_ok_reply(trust(signer), KEY, request, BODY, seal)


def test_the_seal_names_its_key_id_and_version(signer: ReplySigner) -> None:
    seal = signer.seal_ok(KEY, attachment(), BODY)
    assert seal["v"] == 1
    assert seal["kid"] == signer.kid
    assert len(signer.kid) == 16


@pytest.mark.parametrize(
    "case",
    ["unsigned", "not_json", "untrusted_key", "altered_body", "other_request", "other_key",
     "bad_base64", "no_kid"],
)  # fmt: skip
def test_an_ok_reply_is_refused_when(case: str, signer: ReplySigner) -> None:
    request = attachment()
    trusted, body, key, answered = trust(signer), BODY, KEY, request
    seal: bytes | None = encode_json(signer.seal_ok(KEY, request, BODY))
    if case == "unsigned":
        seal = None
    elif case == "not_json":
        seal = b"\x00garbage"
    elif case == "untrusted_key":
        seal = encode_json(ReplySigner(generate_keypair()[0]).seal_ok(KEY, request, BODY))
    elif case == "altered_body":
        body = BODY.replace(b"committed", b"quarantined")
    elif case == "other_request":  # a genuine reply recorded earlier, replayed to a new request
        answered = attachment()
    elif case == "other_key":
        key = KEY.replace("drive-1", "drive-2")
    elif case == "bad_base64":
        doc = json.loads(seal or b"")
        seal = encode_json({**doc, "sig": "!!!"})
    elif case == "no_kid":
        doc = json.loads(seal or b"")
        seal = encode_json({k: v for k, v in doc.items() if k != "kid"})
    with pytest.raises(ReplySignatureError):
        verify_ok_reply(trusted, key, answered, body, seal)


def error_reply(signer: ReplySigner, request: bytes, **document: Any) -> bytes:
    base = {"code": "invalid", "message": "nope", "retryable": False, **document}
    return encode_json({**base, "seal": signer.seal_error(KEY, b"", request, base)})


def test_an_error_reply_verifies_and_returns_its_document_without_the_seal(
    signer: ReplySigner,
) -> None:
    request = attachment()
    doc = verify_error_reply(trust(signer), KEY, request, PAYLOAD_SHA, error_reply(signer, request))
    assert doc == {"code": "invalid", "message": "nope", "retryable": False}


@pytest.mark.parametrize("case", ["unsigned", "altered_code", "flipped_retryable",
                                  "other_payload", "other_request", "not_an_object"])  # fmt: skip
def test_an_error_reply_is_refused_when(case: str, signer: ReplySigner) -> None:
    request = attachment()
    body, payload_sha, answered = error_reply(signer, request), PAYLOAD_SHA, request
    doc = json.loads(body)
    if case == "unsigned":
        body = encode_json({"code": "invalid", "message": "nope"})
    elif case == "altered_code":
        body = encode_json({**doc, "code": "refused"})
    elif case == "flipped_retryable":
        body = encode_json({**doc, "retryable": True})
    elif case == "other_payload":  # the answer to the same attachment with other bytes
        payload_sha = "00" * 32
    elif case == "other_request":
        answered = attachment()
    elif case == "not_an_object":
        body = b"[1, 2]"
    with pytest.raises(ReplySignatureError):
        verify_error_reply(trust(signer), KEY, answered, payload_sha, body)


def test_the_signed_error_body_is_the_document_without_its_seal_in_canonical_json() -> None:
    signed = error_body({"seal": {"x": 1}, "message": "m", "code": "c"})
    assert signed == b'{"code":"c","message":"m"}'


def test_any_of_several_trusted_keys_verifies(signer: ReplySigner) -> None:
    other = ReplySigner(generate_keypair()[0])
    trusted = trusted_reply_keys([other.public_key, signer.public_key])
    request = attachment()
    verify_ok_reply(trusted, KEY, request, BODY, encode_json(signer.seal_ok(KEY, request, BODY)))
    verify_ok_reply(trusted, KEY, request, BODY, encode_json(other.seal_ok(KEY, request, BODY)))


def test_a_trusted_key_must_be_32_bytes() -> None:
    with pytest.raises(ValueError, match="32"):
        trusted_reply_keys([b"short"])
