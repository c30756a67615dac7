"""Zenoh helpers: the key space, sessions, request/reply, the router and its access control.

Named ``transport`` rather than ``zenoh`` so it never shadows the ``zenoh`` package.
"""

from shared.transport.acl import fleet_access_control
from shared.transport.errors import (
    KeySpaceError,
    RemoteError,
    RequestTimeoutError,
    TransportConfigError,
    TransportError,
    TransportUnavailableError,
)
from shared.transport.keys import (
    KEY_PREFIX,
    IngestKey,
    fleet_key,
    ingest_chunk_key,
    ingest_commit_key,
    ingest_status_key,
    model_blob_key,
    model_manifest_key,
    parse_ingest_key,
)
from shared.transport.messages import decode_attachment, decode_json, encode_json
from shared.transport.router import DEFAULT_LISTEN, Router, open_router, run_router
from shared.transport.rpc import Reply, Service, request, serve, wait_until_served
from shared.transport.session import build_config, open_session

__all__ = [
    "DEFAULT_LISTEN",
    "KEY_PREFIX",
    "IngestKey",
    "KeySpaceError",
    "RemoteError",
    "Reply",
    "RequestTimeoutError",
    "Router",
    "Service",
    "TransportConfigError",
    "TransportError",
    "TransportUnavailableError",
    "build_config",
    "decode_attachment",
    "decode_json",
    "encode_json",
    "fleet_access_control",
    "fleet_key",
    "ingest_chunk_key",
    "ingest_commit_key",
    "ingest_status_key",
    "model_blob_key",
    "model_manifest_key",
    "open_router",
    "open_session",
    "parse_ingest_key",
    "request",
    "run_router",
    "serve",
    "wait_until_served",
]
