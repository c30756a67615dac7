"""Fixtures of the edge tests: a spool, a router on a free port, sessions, a fake ingest."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from edge_agent.spool import Spool
from shared.config import ZenohSettings
from shared.protocol import ReplySigner, Signer, generate_keypair, trusted_reply_keys
from shared.transport.router import open_router
from shared.transport.rpc import wait_until_served
from shared.transport.session import open_session
from tests.edge_agent.fake_ingest import FakeIngest

VEHICLE = "car-1"
CHUNK = 4096


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


class Clock:
    """A wall clock in ns that tests move by hand."""

    def __init__(self, start_ns: int = 1_765_000_000 * 1_000_000_000) -> None:
        self.ns = start_ns

    def __call__(self) -> int:
        self.ns += 1_000_000  # every reading is a distinct millisecond
        return self.ns


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def spool(tmp_path: Path, clock: Clock) -> Spool:
    return Spool(tmp_path / "spool", VEHICLE, CHUNK, clock_ns=clock)


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    where = free_endpoint()
    with open_router(ZenohSettings(listen=[where])):
        yield where


def client_session(endpoint: str) -> zenoh.Session:
    return open_session(ZenohSettings(mode="client", connect=[endpoint]))


@pytest.fixture(scope="module")
def keys() -> tuple[bytes, bytes]:
    return generate_keypair()


@pytest.fixture(scope="module")
def reply_signer() -> ReplySigner:
    """The fake ingest's reply key."""
    return ReplySigner(generate_keypair()[0])


@pytest.fixture
def signer(keys: tuple[bytes, bytes], reply_signer: ReplySigner) -> Signer:
    """The vehicle's signer, trusting the fake ingest's replies."""
    return Signer(VEHICLE, keys[0], ingest_keys=trusted_reply_keys([reply_signer.public_key]))


@pytest.fixture
def ingest(
    endpoint: str, keys: tuple[bytes, bytes], reply_signer: ReplySigner
) -> Iterator[FakeIngest]:
    with client_session(endpoint) as session:
        server = FakeIngest(session, {VEHICLE: keys[1]}, reply_signer).start()
        try:
            yield server
        finally:
            server.close()


@pytest.fixture
def edge_session(endpoint: str, ingest: FakeIngest) -> Iterator[zenoh.Session]:
    with client_session(endpoint) as session:
        assert wait_until_served(session, f"visc/v1/ingest/{VEHICLE}/x/status")
        yield session
