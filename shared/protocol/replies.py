"""Signed replies: the ingest signs every reply with its own key, bound to the request it answers.

On a Zenoh network without access control any peer may declare a queryable on the ingest keys and
answer first, so a vehicle trusts no reply for where it came from: it trusts a reply whose **seal**
verifies with an ingest key it was provisioned with (``edge.ingest_keys``), and which answers
exactly the request it sent. The seal is a JSON object::

    {"v": 1, "kid": KEY_ID, "sig": BASE64}

sent as the attachment of an ok reply, and under ``"seal"`` in the JSON document of an error reply
(``{"code", "message", "retryable", "seal"}``). ``kid`` names the signing key (16 hex digits of the
sha256 of its raw public key, as model keys are named); ``sig`` is the ed25519 signature (base64,
padded) over, as UTF-8, the lines joined by ``\\n``::

    visc-ingest-reply
    {v}
    {kid}
    {key}                          the key the request was sent to
    {sha256 of the request's attachment bytes, hex}
    {sha256 of the request's payload, hex; "-" in an ok reply}
    {kind}                         ok | error
    {sha256 of the reply body, hex}

The request's attachment carries the vehicle's fresh nonce, its timestamp and fields, and its
signature over the payload's sha256, so a reply bound to it answers that one request and no other:
a reply recorded earlier and replayed to a later request does not verify. An ok reply needs no
payload hash of its own: the ingest answers ok only to a request whose signature it verified over
that payload. An error reply may answer a request that did not verify, so it binds the payload's
hash too. The reply body is an ok reply's payload bytes, or an error reply's document without
``seal`` in canonical JSON (:func:`shared.transport.messages.encode_json`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Final, Literal

from shared.errors import InvalidInputError
from shared.protocol.errors import ProtocolError
from shared.protocol.signing import key_id, public_key_of, sign_detached, verify_detached
from shared.transport.messages import decode_json, encode_json

REPLY_DOMAIN: Final = "visc-ingest-reply"
SEAL_VERSION: Final = 1
#: Where an error reply's document carries its seal.
SEAL_FIELD: Final = "seal"
_NO_PAYLOAD: Final = "-"

#: Trusted reply keys by key id (see :func:`trusted_reply_keys`).
ReplyKeys = Mapping[str, bytes]
ReplyKind = Literal["ok", "error"]


class ReplySignatureError(ProtocolError):
    """A reply that is unsigned, signed by an untrusted key, altered, or answers another request."""


def trusted_reply_keys(public_keys: Iterable[bytes]) -> dict[str, bytes]:
    """The reply keys a vehicle accepts, by key id (each a raw 32-byte ed25519 public key)."""
    keys: dict[str, bytes] = {}
    for key in public_keys:
        if not isinstance(key, bytes) or len(key) != 32:
            raise ValueError("an ed25519 public key is 32 raw bytes")
        keys[key_id(key)] = key
    return keys


def _sha256(data: bytes | None) -> str:
    return hashlib.sha256(data or b"").hexdigest()


def reply_message(
    kid: str, key: str, attachment_sha256: str, payload_sha256: str, kind: ReplyKind, body: bytes
) -> bytes:
    """The bytes a reply's seal signs (see the module docstring)."""
    lines = [
        REPLY_DOMAIN,
        str(SEAL_VERSION),
        kid,
        key,
        attachment_sha256,
        payload_sha256,
        kind,
        _sha256(body),
    ]
    return "\n".join(lines).encode()


def error_body(document: Mapping[str, Any]) -> bytes:
    """The signed body of an error reply: its document without the seal, canonical JSON."""
    return encode_json({k: v for k, v in document.items() if k != SEAL_FIELD})


@dataclass(frozen=True)
class ReplySigner:
    """The ingest's reply-signing key."""

    private_key: bytes = field(repr=False)
    public_key: bytes = field(init=False)
    kid: str = field(init=False)

    def __post_init__(self) -> None:
        public = public_key_of(self.private_key)  # checks the key is 32 bytes
        object.__setattr__(self, "public_key", public)
        object.__setattr__(self, "kid", key_id(public))

    def _seal(self, message: bytes) -> dict[str, Any]:
        kid, signature = sign_detached(message, self.private_key)
        return {"v": SEAL_VERSION, "kid": kid, "sig": signature}

    def seal_ok(self, key: str, attachment: bytes | None, body: bytes) -> dict[str, Any]:
        """The seal of an ok reply ``body`` to the request with ``attachment`` on ``key``."""
        message = reply_message(self.kid, key, _sha256(attachment), _NO_PAYLOAD, "ok", body)
        return self._seal(message)

    def seal_error(
        self, key: str, payload: bytes, attachment: bytes | None, document: Mapping[str, Any]
    ) -> dict[str, Any]:
        """The seal of an error reply's ``document`` (without its seal) to a request."""
        message = reply_message(
            self.kid, key, _sha256(attachment), _sha256(payload), "error", error_body(document)
        )
        return self._seal(message)


def _verify(trusted: ReplyKeys, seal: Any, message_of: Any, what: str) -> None:
    if not isinstance(seal, dict):
        raise ReplySignatureError(f"{what} is not signed")
    kid, signature = seal.get("kid"), seal.get("sig")
    if seal.get("v") != SEAL_VERSION or not isinstance(kid, str) or not isinstance(signature, str):
        raise ReplySignatureError(f"{what}: its seal is malformed")
    verify_detached(
        message_of(kid), kid, signature, trusted, ReplySignatureError, what,
        untrusted="not a trusted ingest key (forged, or the answer to another request)",
    )  # fmt: skip


def verify_ok_reply(
    trusted: ReplyKeys, key: str, attachment: bytes | None, body: bytes, seal: bytes | None
) -> None:
    """Check an ok reply's seal (its attachment), or raise :class:`ReplySignatureError`.

    Args:
        trusted: the ingest keys the vehicle accepts.
        key: the key the request was sent to.
        attachment: the request's attachment bytes, exactly as sent.
        body: the reply's payload.
        seal: the reply's attachment.
    """
    what = f"reply from {key}"
    if seal is None:
        raise ReplySignatureError(f"{what} is not signed")
    try:
        doc = decode_json(seal, f"{what}: seal")
    except InvalidInputError as err:
        raise ReplySignatureError(f"{what}: its seal is not JSON: {err}") from err
    digest = _sha256(attachment)
    _verify(
        trusted, doc, lambda kid: reply_message(kid, key, digest, _NO_PAYLOAD, "ok", body), what
    )


def verify_error_reply(
    trusted: ReplyKeys, key: str, attachment: bytes | None, payload_sha256: str, body: bytes
) -> dict[str, Any]:
    """Check an error reply's seal; return its document (without the seal).

    Args:
        trusted: the ingest keys the vehicle accepts.
        key: the key the request was sent to.
        attachment: the request's attachment bytes, exactly as sent.
        payload_sha256: the hex sha256 of the request's payload.
        body: the error reply's payload (a JSON document).

    Raises:
        ReplySignatureError: not a sealed document, or its seal does not verify.
    """
    what = f"error reply from {key}"
    try:
        doc = decode_json(body, what)
    except InvalidInputError as err:
        raise ReplySignatureError(f"{what} is not a signed document: {err}") from err
    if not isinstance(doc, dict):
        raise ReplySignatureError(f"{what} is not a signed document")
    signed = error_body(doc)
    digest = _sha256(attachment)
    _verify(
        trusted,
        doc.get(SEAL_FIELD),
        lambda kid: reply_message(kid, key, digest, payload_sha256, "error", signed),
        what,
    )
    return {k: v for k, v in doc.items() if k != SEAL_FIELD}
