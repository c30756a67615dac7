"""Request signing: ed25519 keys per vehicle, signatures over a canonical byte string.

Every request's attachment is a JSON object (sent with
:func:`shared.transport.messages.encode_attachment`) holding the auth fields and the request's
own fields (:mod:`shared.protocol.records`):

==========  =====================================================================
field       meaning
==========  =====================================================================
``v``       protocol version, :data:`~shared.protocol.records.PROTOCOL_VERSION`
``vehicle`` the signing vehicle's id; must equal the vehicle of the key path
``ts_ns``   the sender's wall clock, int nanoseconds since the epoch
``nonce``   16 random bytes as 32 lower-case hex digits, never reused
``sig``     base64 (standard, padded) of the 64-byte ed25519 signature
==========  =====================================================================

The signature covers, as UTF-8, the lines joined by ``\\n``::

    visc-upload
    {v}
    {vehicle}
    {key_expr}
    {ts_ns}
    {nonce}
    {sha256 of the payload, hex}
    {canonical JSON of the other fields}

where the canonical JSON is the attachment minus ``v``, ``vehicle``, ``ts_ns``, ``nonce`` and
``sig``, with sorted keys, no spaces, ASCII only (``json.dumps(..., sort_keys=True,
separators=(",", ":"))``). The key path binds the request to one vehicle, one log and one chunk
index; the payload hash binds the bytes; the fields bind the request's claims (hashes, sizes).

Replay protection is the server's: ``ts_ns`` must be within its window of the server clock, and
the nonce must not have been seen (see :mod:`shared.protocol.replay`). So a **retry is a new
request**: sign each attempt afresh (:func:`shared.protocol.client.signed_request` does).
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import re
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final, Protocol

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from shared.files import write_atomic
from shared.protocol.errors import KeyFileError, ProtocolInputError, SignatureError
from shared.protocol.records import PROTOCOL_VERSION

AUTH_FIELDS: Final = ("v", "vehicle", "ts_ns", "nonce", "sig")
DOMAIN: Final = "visc-upload"
NONCE_BYTES: Final = 16
_NONCE: Final = re.compile(r"[0-9a-f]{32}")
_KEY_BYTES: Final = 32
_PEM_LABEL: Final = b"-----BEGIN PRIVATE KEY-----"


def generate_keypair() -> tuple[bytes, bytes]:
    """A fresh ed25519 key pair as ``(private 32 raw bytes, public 32 raw bytes)``."""
    key = Ed25519PrivateKey.generate()
    return _raw_private(key), public_key_of(_raw_private(key))


def _raw_private(key: Ed25519PrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.Raw, serialization.PrivateFormat.Raw, serialization.NoEncryption()
    )


def _private(private_key: bytes) -> Ed25519PrivateKey:
    if not isinstance(private_key, bytes) or len(private_key) != _KEY_BYTES:
        raise KeyFileError("an ed25519 private key is 32 raw bytes")
    return Ed25519PrivateKey.from_private_bytes(private_key)


def public_key_of(private_key: bytes) -> bytes:
    """The 32-byte public key of a 32-byte private key."""
    return (
        _private(private_key)
        .public_key()
        .public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    )


class PublicKeys(Protocol):
    """Trusted public keys by key id: a dict, or :class:`shared.releases.TrustedKeys`."""

    def get(self, key: str, /) -> bytes | None:
        """The raw 32-byte public key with this id, or None when it is not trusted."""
        ...


def key_id(public_key: bytes) -> str:
    """The id of a 32-byte public key: 16 hex digits of its sha256 (model, round and reply keys)."""
    return hashlib.sha256(public_key).hexdigest()[:16]


def sign_detached(message: bytes, private_key: bytes) -> tuple[str, str]:
    """Sign ``message`` with a 32-byte ed25519 key: (signer key id, base64 signature)."""
    signature = _private(private_key).sign(message)
    return key_id(public_key_of(private_key)), base64.b64encode(signature).decode("ascii")


def verify_detached(
    message: bytes,
    signer: str,
    signature: str,
    trusted: PublicKeys,
    refused: type[Exception],
    what: str,
    *,
    untrusted: str = "not trusted",
) -> None:
    """Check that the trusted key ``signer`` (a key id) made ``signature`` over ``message``.

    Raises:
        refused: unsigned, an untrusted signer, or a signature that does not verify.
    """
    if not (signer and signature):
        raise refused(f"{what} is not signed")
    public = trusted.get(signer)
    if public is None:
        raise refused(f"{what}: signed by key {signer}, {untrusted}")
    try:
        raw = base64.b64decode(signature, validate=True)
        Ed25519PublicKey.from_public_bytes(public).verify(raw, message)
    except (binascii.Error, InvalidSignature, ValueError) as err:
        raise refused(
            f"{what}: signature of key {signer} does not verify (altered, forged or not base64)"
        ) from err


def save_private_key(path: Path | str, private_key: bytes) -> Path:
    """Write the key as PKCS#8 PEM, mode 0600, atomically and durably (:mod:`shared.files`)."""
    path = Path(path)
    pem = _private(private_key).private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, pem, mode=0o600)
    except OSError as err:
        raise KeyFileError(f"cannot write private key {path}: {err}") from err
    return path


def load_private_key(path: Path | str) -> bytes:
    """Read a key written by :func:`save_private_key` (PEM PKCS#8, or 32 raw bytes)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise KeyFileError(f"cannot read private key {path}: {err}") from err
    if len(data) == _KEY_BYTES and _PEM_LABEL not in data:
        return data
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as err:
        raise KeyFileError(f"{path}: not a PEM private key: {err}") from err
    if not isinstance(key, Ed25519PrivateKey):
        raise KeyFileError(f"{path}: not an ed25519 private key ({type(key).__name__})")
    return _raw_private(key)


def new_nonce() -> str:
    """16 random bytes as hex."""
    return secrets.token_hex(NONCE_BYTES)


def canonical_message(key_expr: str, payload_sha256: str, auth: Mapping[str, Any]) -> bytes:
    """The bytes a request's signature covers (see the module docstring)."""
    fields = {k: v for k, v in auth.items() if k not in AUTH_FIELDS}
    try:
        body = json.dumps(fields, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ProtocolInputError(f"{key_expr}: request fields are not plain JSON: {err}") from err
    lines = [
        DOMAIN,
        str(auth.get("v")),
        str(auth.get("vehicle")),
        key_expr,
        str(auth.get("ts_ns")),
        str(auth.get("nonce")),
        payload_sha256,
        body,
    ]
    return "\n".join(lines).encode()


def sign_request(
    private_key: bytes,
    key_expr: str,
    payload: bytes,
    *,
    vehicle: str,
    now_ns: int,
    nonce: str | None = None,
    fields: Mapping[str, Any] | None = None,
    payload_sha256: str | None = None,
) -> dict[str, Any]:
    """The attachment of a signed request: ``fields`` plus the auth fields.

    Args:
        private_key: the vehicle's 32-byte ed25519 private key.
        key_expr: the concrete key the request goes to.
        payload: the request's payload bytes.
        vehicle: the vehicle's id (as in the key path).
        now_ns: the wall clock, epoch nanoseconds.
        nonce: 32 hex digits; a fresh random one when None.
        fields: the request's own fields (e.g. :meth:`ChunkHeader.to_fields`).
        payload_sha256: the payload's hex sha256 when already known (saves hashing it again).
    """
    own = dict(fields or {})
    clash = set(own) & set(AUTH_FIELDS)
    if clash:
        raise ProtocolInputError(f"request fields cannot use the auth names {sorted(clash)}")
    auth: dict[str, Any] = {
        **own,
        "v": PROTOCOL_VERSION,
        "vehicle": vehicle,
        "ts_ns": int(now_ns),
        "nonce": nonce if nonce is not None else new_nonce(),
    }
    digest = payload_sha256 or hashlib.sha256(payload).hexdigest()
    signature = _private(private_key).sign(canonical_message(key_expr, digest, auth))
    auth["sig"] = base64.b64encode(signature).decode()
    return auth


def check_auth_fields(auth: Mapping[str, Any], key_expr: str) -> None:
    """Refuse an attachment whose auth fields are missing or malformed (SignatureError)."""
    if auth.get("v") != PROTOCOL_VERSION:
        raise SignatureError(
            f"{key_expr}: protocol version {auth.get('v')!r} is not {PROTOCOL_VERSION} "
            "(or the request is not signed)"
        )
    if not isinstance(auth.get("vehicle"), str):
        raise SignatureError(f"{key_expr}: request is not signed: no 'vehicle' field")
    ts = auth.get("ts_ns")
    if isinstance(ts, bool) or not isinstance(ts, int):
        raise SignatureError(f"{key_expr}: request is not signed: 'ts_ns' must be an integer")
    nonce = auth.get("nonce")
    if not isinstance(nonce, str) or not _NONCE.fullmatch(nonce):
        raise SignatureError(f"{key_expr}: 'nonce' must be 32 lower-case hex digits")
    if not isinstance(auth.get("sig"), str):
        raise SignatureError(f"{key_expr}: request is not signed: no 'sig' field")


def verify_request(
    public_key: bytes,
    key_expr: str,
    payload: bytes,
    auth: Mapping[str, Any],
    *,
    payload_sha256: str | None = None,
) -> None:
    """Check the signature of a request, or raise :class:`SignatureError`.

    This checks the signature only; the replay window, the nonce and the vehicle's binding to
    the key path are the server's (:mod:`shared.protocol.replay`, the ingest service).

    Args:
        public_key: the vehicle's 32-byte ed25519 public key.
        key_expr: the key the request arrived on.
        payload: its payload.
        auth: its decoded attachment.
        payload_sha256: a hash to verify against instead of hashing ``payload``. A server
            may pass the hash the request claims (e.g. ``chunk_sha256``) and then check the
            payload against that claim itself, to tell corruption from forgery.
    """
    check_auth_fields(auth, key_expr)
    try:
        signature = base64.b64decode(str(auth["sig"]), validate=True)
    except (binascii.Error, ValueError) as err:
        raise SignatureError(f"{key_expr}: 'sig' is not base64") from err
    if len(public_key) != _KEY_BYTES:
        raise SignatureError(f"{key_expr}: the vehicle's public key is not 32 bytes")
    digest = payload_sha256 or hashlib.sha256(payload).hexdigest()
    message = canonical_message(key_expr, digest, auth)
    try:
        Ed25519PublicKey.from_public_bytes(public_key).verify(signature, message)
    except InvalidSignature as err:
        raise SignatureError(
            f"{key_expr}: signature of vehicle {auth.get('vehicle')!r} does not verify"
        ) from err
