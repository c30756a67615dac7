"""Fixtures for the ingest tests: a router on a free loopback port, client sessions, a real
catalog (SQLite file) and store (files), an ingest service, registered vehicles that trust the
service's reply key (every reply a test gets is verified)."""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from ingest.service import IngestService
from ingest.settings import IngestSettings
from shared.catalog import Catalog, open_catalog
from shared.config import CatalogSettings, StoreSettings, ZenohSettings
from shared.protocol import Signer, generate_keypair
from shared.store import ObjectStore, open_store
from shared.transport import ingest_status_key, open_router, open_session, wait_until_served
from tests.ingest.client import Uploader
from tests.ingest.logs import write_drive_log


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


@dataclass
class Fleet:
    """The running pieces of one test."""

    endpoint: str
    settings: IngestSettings
    catalog: Catalog
    store: ObjectStore
    service: IngestService
    session: zenoh.Session  # the vehicles' client session
    keys: dict[str, bytes]
    service_session: zenoh.Session | None = None  # the session the service serves on

    @property
    def ingest_keys(self) -> dict[str, bytes]:
        """The reply keys the vehicles trust: the service's own."""
        signer = self.service.replies.signer
        return {signer.kid: signer.public_key}

    def signer(self, vehicle: str) -> Signer:
        """``vehicle``'s signer, trusting the service's replies only."""
        return Signer(vehicle, self.keys[vehicle], ingest_keys=self.ingest_keys)

    def uploader(self, vehicle: str, **kwargs: Any) -> Uploader:
        return Uploader(self.session, self.signer(vehicle), **kwargs)

    def add_vehicle(self, vehicle: str) -> bytes:
        private, public = generate_keypair()
        self.catalog.add_vehicle(vehicle, public)
        self.keys[vehicle] = private
        return private


def ingest_settings(tmp_path: Path, **ingest: Any) -> IngestSettings:
    return IngestSettings.model_validate(
        {
            "data_dir": tmp_path / "data",
            "catalog": {"url": f"sqlite:///{tmp_path / 'catalog.sqlite'}"},
            "store": {"root": str(tmp_path / "store")},
            "ingest": {"staging_dir": str(tmp_path / "staging"), "metrics_port": None, **ingest},
        }
    )


@pytest.fixture
def make_fleet(tmp_path: Path) -> Iterator[Callable[..., Fleet]]:
    """Start router, catalog, store, ingest service and a vehicle session (closed at the end)."""
    opened: list[Any] = []

    def make(
        store_settings: StoreSettings | None = None,
        catalog_url: str | None = None,
        **ingest: Any,
    ) -> Fleet:
        endpoint = free_endpoint()
        settings = ingest_settings(tmp_path, **ingest)
        if store_settings is not None:
            settings.store = store_settings
        if catalog_url is not None:
            settings.catalog = CatalogSettings(url=catalog_url)
        router = open_router(ZenohSettings(listen=[endpoint]))
        opened.append(router)
        catalog = open_catalog(settings.catalog)
        opened.append(catalog)
        store = open_store(settings.store)
        opened.append(store)
        client = ZenohSettings(mode="client", connect=[endpoint])
        server_session = open_session(client)
        opened.append(server_session)
        service = IngestService(settings, store, catalog)
        service.start(server_session)
        opened.append(service)
        session = open_session(client)
        opened.append(session)
        fleet = Fleet(endpoint, settings, catalog, store, service, session, {}, server_session)
        for vehicle in ("car-a", "car-b"):
            fleet.add_vehicle(vehicle)
        for kind in ("status", "commit"):
            key = ingest_status_key("car-a", "probe")
            key = key if kind == "status" else key.replace("/status", "/commit")
            assert wait_until_served(session, key)
        assert wait_until_served(session, "visc/v1/ingest/car-a/probe/chunk/0")
        return fleet

    yield make
    for thing in reversed(opened):
        thing.close()


@pytest.fixture
def fleet(make_fleet: Callable[..., Fleet]) -> Fleet:
    return make_fleet()


@pytest.fixture(scope="module")
def good_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A valid 5 s drive log (about 170 kB)."""
    return write_drive_log(tmp_path_factory.mktemp("logs") / "good.mcap")
