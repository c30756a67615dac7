"""Sending signed requests: one fresh signature (timestamp, nonce) per attempt.

:func:`shared.transport.rpc.request` with a retry policy resends the same attachment, which the
server would refuse as a replay; :func:`signed_request` signs each attempt anew instead, and
retries what :func:`~shared.transport.rpc.request` would (timeouts, unreachable network, a
remote ``unavailable``).
"""

from __future__ import annotations

import hashlib
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import zenoh

from shared.errors import UnavailableError
from shared.protocol.records import ChunkHeader, UploadRef
from shared.protocol.signing import sign_request
from shared.retry import Clock, OnRetry, RetryPolicy, Sleep
from shared.transport.rpc import Reply, request


@dataclass(frozen=True)
class Signer:
    """A vehicle's identity: its id and private key, and the wall clock it stamps with."""

    vehicle: str
    private_key: bytes = field(repr=False)
    clock_ns: Callable[[], int] = time.time_ns

    def attachment(
        self,
        key_expr: str,
        payload: bytes,
        fields: Mapping[str, Any] | None = None,
        payload_sha256: str | None = None,
    ) -> dict[str, Any]:
        """The signed attachment of one attempt."""
        return sign_request(
            self.private_key,
            key_expr,
            payload,
            vehicle=self.vehicle,
            now_ns=self.clock_ns(),
            fields=fields,
            payload_sha256=payload_sha256,
        )


def signed_request(
    session: zenoh.Session,
    signer: Signer,
    key: str,
    payload: bytes = b"",
    fields: Mapping[str, Any] | None = None,
    *,
    timeout_s: float = 10.0,
    policy: RetryPolicy | None = None,
    clock: Clock = time.monotonic,
    sleep: Sleep = time.sleep,
    rng: random.Random | None = None,
    on_retry: OnRetry | None = None,
    payload_sha256: str | None = None,
) -> Reply:
    """Sign and send one request; with ``policy``, retry with a new signature each time.

    ``payload_sha256``: the payload's hex sha256 when the caller already has it (a chunk's
    ``chunk_sha256``), so a 1 MiB chunk is hashed once per request, not twice.

    Raises what :func:`shared.transport.rpc.request` raises.
    """
    digest = payload_sha256 or hashlib.sha256(payload).hexdigest()

    def attempt() -> Reply:
        attached = signer.attachment(key, payload, fields, payload_sha256=digest)
        return request(session, key, payload, attachment=attached, timeout_s=timeout_s)

    if policy is None:
        return attempt()
    return policy.call(
        attempt, retry_on=(UnavailableError,), clock=clock, sleep=sleep, rng=rng, on_retry=on_retry
    )


def chunk_fields(ref: UploadRef, chunk: bytes, sha256: str | None = None) -> dict[str, Any]:
    """The attachment fields of a chunk request for ``chunk`` of the upload ``ref``.

    ``sha256``: the chunk's hex sha256 when already computed (else it is hashed here).
    """
    return ChunkHeader(ref, sha256 or hashlib.sha256(chunk).hexdigest()).to_fields()
