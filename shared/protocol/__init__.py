"""The upload protocol between the edge agent and the ingest service (version 1).

Records and their JSON fields: :mod:`shared.protocol.records`. Signing and verification of
requests (ed25519, a canonical byte string): :mod:`shared.protocol.signing`. Replay protection
(a time window and persisted nonces): :mod:`shared.protocol.replay`. Sending a signed request,
re-signed on each retry: :mod:`shared.protocol.client`. Replies signed by the ingest and bound to
their request: :mod:`shared.protocol.replies`. Keys: :mod:`shared.transport.keys`.
"""

from shared.protocol.client import (
    Signer,
    UnverifiedReplyError,
    chunk_fields,
    signed_request,
    verified_request,
)
from shared.protocol.errors import (
    AuthError,
    KeyFileError,
    ProtocolError,
    ProtocolInputError,
    ReplayError,
    SignatureError,
    UnknownVehicleError,
    VehicleMismatchError,
)
from shared.protocol.records import (
    PROTOCOL_VERSION,
    ChunkAck,
    ChunkHeader,
    CommitReply,
    CommitRequest,
    StatusReply,
    UploadRef,
    chunk_count,
    expand,
    expected_chunk_size,
    ranges,
)
from shared.protocol.replay import DEFAULT_WINDOW_S, ReplayGuard
from shared.protocol.replies import ReplySignatureError, ReplySigner, trusted_reply_keys
from shared.protocol.signing import (
    AUTH_FIELDS,
    canonical_message,
    check_auth_fields,
    generate_keypair,
    load_private_key,
    new_nonce,
    public_key_of,
    save_private_key,
    sign_request,
    verify_request,
)

__all__ = [
    "AUTH_FIELDS",
    "DEFAULT_WINDOW_S",
    "PROTOCOL_VERSION",
    "AuthError",
    "ChunkAck",
    "ChunkHeader",
    "CommitReply",
    "CommitRequest",
    "KeyFileError",
    "ProtocolError",
    "ProtocolInputError",
    "ReplayError",
    "ReplayGuard",
    "ReplySignatureError",
    "ReplySigner",
    "SignatureError",
    "Signer",
    "StatusReply",
    "UnknownVehicleError",
    "UnverifiedReplyError",
    "UploadRef",
    "VehicleMismatchError",
    "canonical_message",
    "check_auth_fields",
    "chunk_count",
    "chunk_fields",
    "expand",
    "expected_chunk_size",
    "generate_keypair",
    "load_private_key",
    "new_nonce",
    "public_key_of",
    "ranges",
    "save_private_key",
    "sign_request",
    "signed_request",
    "trusted_reply_keys",
    "verified_request",
    "verify_request",
]
