"""The transport's bounds against hostile peers, on a real router on loopback (issue 15).

Floods before authentication (defect 2): a thousand idle TCP connections must not lock a vehicle
out. Message size (defect 7): a message over ``max_message_bytes`` is dropped by whichever node
would have to reassemble it (the router, the serving session, the querying session) before any
handler sees it, while a 1 MiB chunk with its signed attachment passes.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh

from shared.config import MiB, ZenohSettings
from shared.protocol import Signer, generate_keypair
from shared.transport.errors import RequestTimeoutError, TransportUnavailableError
from shared.transport.router import open_router
from shared.transport.rpc import request, serve, wait_until_served
from shared.transport.session import open_session
from tests.shared.transport.conftest import client_settings, free_endpoint
from tests.shared.transport.flood import ADMITTED_WITHIN_MS, Flood, ensure_open_files, port_of

FLOOD = 1000
KEY = "test/bounds/echo"
BOUND = ZenohSettings().max_message_bytes


def _echo(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
    return payload


def test_a_vehicle_is_admitted_while_a_thousand_idle_connections_are_open() -> None:
    ensure_open_files(2 * FLOOD + 512)  # the router's end and the flood's end, in one process
    endpoint = free_endpoint()
    with (
        open_router(ZenohSettings(listen=[endpoint])),
        open_session(client_settings(endpoint)) as ingest,
        serve(ingest, KEY, _echo),
        Flood(port_of(endpoint), FLOOD) as flood,
    ):
        flood.refill()  # all of them open and idle right now, none answered
        received = threading.Event()
        subscriber = ingest.declare_subscriber(f"{KEY}/put", lambda _s: received.set())
        try:
            with open_session(client_settings(endpoint), overrides=ADMITTED_WITHIN_MS) as vehicle:
                assert wait_until_served(vehicle, KEY)
                assert request(vehicle, KEY, b"ping").payload == b"ping"
                for _ in range(50):  # the subscription may still be on its way to the router
                    vehicle.put(f"{KEY}/put", b"telemetry")
                    if received.wait(0.2):
                        break
                assert received.is_set()
        finally:
            subscriber.undeclare()
        assert len(flood.sockets) == FLOOD


def test_zenohs_own_accept_limits_lock_a_vehicle_out_under_the_same_flood() -> None:
    """The control: the flood above does bite with Zenoh's defaults (100 pending, 10 s)."""
    ensure_open_files(2 * FLOOD + 512)
    endpoint = free_endpoint()
    zenoh_defaults = ZenohSettings(listen=[endpoint], accept_pending=100, accept_timeout_ms=10_000)
    with open_router(zenoh_defaults), Flood(port_of(endpoint), FLOOD) as flood:
        flood.refill()
        with pytest.raises(TransportUnavailableError):
            open_session(client_settings(endpoint), overrides=ADMITTED_WITHIN_MS).close()


@dataclass
class Path3:
    """A querier, a router and a server session, each with its own bound."""

    client: zenoh.Session
    server: zenoh.Session
    seen: list[int]
    reply_size: list[int]


@pytest.fixture
def path3(request: pytest.FixtureRequest) -> Iterator[Path3]:
    """Only the node named by the test's parameter keeps the default bound; the others 4x it."""
    tight = request.param
    big = {"max_message_bytes": 4 * BOUND}
    endpoint = free_endpoint()
    seen: list[int] = []
    reply_size = [0]  # 0: echo the request

    def handler(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
        seen.append(len(payload))
        return b"r" * reply_size[0] if reply_size[0] else payload

    def settings(node: str, **kwargs: object) -> ZenohSettings:
        return ZenohSettings(**kwargs, **({} if node == tight else big))  # type: ignore[arg-type]

    with (
        open_router(settings("router", listen=[endpoint])),
        open_session(settings("server", mode="client", connect=[endpoint])) as server,
        open_session(settings("client", mode="client", connect=[endpoint])) as client,
        serve(server, KEY, handler),
    ):
        assert wait_until_served(client, KEY)
        yield Path3(client, server, seen, reply_size)


def _one_chunk_request(client: zenoh.Session) -> bytes:
    """A 1 MiB chunk with a real signed attachment, as a vehicle sends it."""
    signer = Signer("veh-0001", generate_keypair()[0])
    chunk = os.urandom(MiB)
    attachment = signer.attachment(KEY, chunk, {"index": 0, "log_sha256": "0" * 64})
    return request(client, KEY, chunk, attachment=attachment, timeout_s=10.0).payload


@pytest.mark.parametrize("path3", ["router", "server"], indirect=True)
def test_a_request_over_the_bound_never_reaches_the_handler_and_a_chunk_still_passes(
    path3: Path3,
) -> None:
    # A chunk first: with shared memory on, its pool would now be set up, and a message put in
    # it would skip the bound (it arrives as a reference); shared memory is off by default.
    assert len(_one_chunk_request(path3.client)) == MiB
    with pytest.raises(RequestTimeoutError):
        request(path3.client, KEY, b"x" * (BOUND + 1), timeout_s=3.0)
    assert path3.seen == [MiB]
    assert len(_one_chunk_request(path3.client)) == MiB  # the link is still fine afterwards
    assert path3.seen == [MiB, MiB]


@pytest.mark.parametrize("path3", ["client"], indirect=True)
def test_a_reply_over_the_bound_never_reaches_the_querier(path3: Path3) -> None:
    assert len(_one_chunk_request(path3.client)) == MiB  # as above: a chunk first
    path3.reply_size[0] = BOUND + 1  # a forged 'model blob' far over any real one
    with pytest.raises(RequestTimeoutError):
        request(path3.client, KEY, b"blob 0", timeout_s=3.0)
    path3.reply_size[0] = 0
    assert len(_one_chunk_request(path3.client)) == MiB
    assert path3.seen == [MiB, len(b"blob 0"), MiB]
