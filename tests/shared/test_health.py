"""The health endpoint over real HTTP: liveness, readiness with real catalogs and stores, 404."""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
from prometheus_client import CollectorRegistry, Counter

from shared.catalog import open_catalog
from shared.config import CatalogSettings
from shared.errors import UnavailableError
from shared.health import (
    MAX_REASON_CHARS,
    Check,
    HealthServer,
    catalog_check,
    port_number,
    store_check,
)
from shared.store import FileStore
from tests.servers.health import get
from tests.servers.postgres import PostgresServer, with_database


@pytest.fixture
def registry() -> CollectorRegistry:
    registry = CollectorRegistry()
    Counter("visc_test_things", "Things", registry=registry).inc(3)
    return registry


@contextlib.contextmanager
def serving(registry: CollectorRegistry, checks: dict[str, Check]) -> Iterator[int]:
    """A server on a free port, closed after the block."""
    with HealthServer(registry, checks) as server:
        yield server.serve(0)


def test_healthz_metrics_and_readyz_answer_and_other_paths_are_404(
    registry: CollectorRegistry,
) -> None:
    with serving(registry, {"fine": lambda: None}) as port:
        assert get(port, "/healthz") == (200, "text/plain; charset=utf-8", "ok\n")
        status, kind, body = get(port, "/metrics")
        assert status == 200
        assert kind.startswith("text/plain; version=")
        assert "visc_test_things_total 3.0" in body
        status, kind, body = get(port, "/readyz")
        assert (status, kind) == (200, "application/json")
        assert json.loads(body) == {"ready": True, "checks": ["fine"]}
        for path in ("/", "/metrics/extra", "/favicon.ico", "/healthz/x", "/ready"):
            assert get(port, path)[0] == 404, path
        assert get(port, "/healthz?probe=1")[0] == 200
        assert get(port, "/healthz", "HEAD")[:2] == (200, "text/plain; charset=utf-8")
        assert get(port, "/healthz", "POST")[0] == 501


def test_a_failing_check_makes_readyz_503_with_its_reason(registry: CollectorRegistry) -> None:
    def broken() -> None:
        raise ConnectionError("the thing is down\nsecond line never shown " + "x" * 500)

    with serving(registry, {"fine": lambda: None, "thing": broken}) as port:
        status, kind, body = get(port, "/readyz")
        assert (status, kind) == (503, "application/json")
        doc = json.loads(body)
        assert doc["ready"] is False
        assert doc["checks"] == ["fine", "thing"]
        assert doc["failed"] == {"thing": "the thing is down"}
        assert get(port, "/healthz")[0] == 200  # alive, only not ready


def test_a_check_added_later_counts_and_long_reasons_are_cut(registry: CollectorRegistry) -> None:
    with HealthServer(registry) as server:
        port = server.serve(0)
        assert get(port, "/readyz")[0] == 200

        def long_reason() -> None:
            raise RuntimeError("y" * 1000)

        server.add_check("late", long_reason)
        status, _, body = get(port, "/readyz")
        assert status == 503
        assert json.loads(body)["failed"]["late"] == "y" * MAX_REASON_CHARS


def test_a_port_in_use_is_an_unavailable_error_naming_it(registry: CollectorRegistry) -> None:
    with HealthServer(registry) as first:
        port = first.serve(0)
        with pytest.raises(UnavailableError, match=f"127.0.0.1:{port}"):
            HealthServer(registry).serve(port)


def test_readiness_fails_when_the_sqlite_catalog_directory_is_removed(
    registry: CollectorRegistry, tmp_path: Path
) -> None:
    folder = tmp_path / "catalog-dir"
    catalog = open_catalog(CatalogSettings(url=f"sqlite:///{folder / 'catalog.sqlite'}"))
    try:
        with serving(registry, {"catalog": catalog_check(catalog)}) as port:
            assert get(port, "/readyz")[0] == 200
            shutil.rmtree(folder)
            status, _, body = get(port, "/readyz")
            assert status == 503
            reason = json.loads(body)["failed"]["catalog"]
            assert reason == f"catalog file {folder / 'catalog.sqlite'} is gone"
    finally:
        catalog.close()


def test_readiness_fails_when_the_store_root_is_not_a_directory(
    registry: CollectorRegistry, tmp_path: Path
) -> None:
    root = tmp_path / "store"
    store = FileStore(root)
    with serving(registry, {"store": store_check(store)}) as port:
        assert get(port, "/readyz")[0] == 200
        shutil.rmtree(root)
        root.write_text("a file where the store's root was")
        status, _, body = get(port, "/readyz")
        assert status == 503
        assert "root is not a writable directory" in json.loads(body)["failed"]["store"]


@pytest.mark.postgres
def test_readiness_fails_when_the_postgresql_database_goes_away(
    registry: CollectorRegistry, postgres_server: PostgresServer
) -> None:
    url = postgres_server.create_database("visc_health")
    catalog = open_catalog(CatalogSettings(url=url, connect_timeout_s=2))
    try:
        with serving(registry, {"catalog": catalog_check(catalog)}) as port:
            assert get(port, "/readyz")[0] == 200
            name = url.rsplit("/", 1)[1]
            admin = with_database(postgres_server.admin_url, "postgres")
            with psycopg.connect(admin, autocommit=True, connect_timeout=10) as conn:
                conn.execute(f'DROP DATABASE "{name}" WITH (FORCE)')
            for _ in range(2):  # the killed connection, then the failed reconnect
                status, _, body = get(port, "/readyz")
                assert status == 503
                assert "catalog" in json.loads(body)["failed"]
    finally:
        catalog.close()


def test_port_number_takes_0_to_65535_only() -> None:
    assert [port_number(t) for t in ("0", "9464", "65535")] == [0, 9464, 65535]
    for bad in ("-1", "65536", "http", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            port_number(bad)
