"""Fixtures for the catalog suite (`catalog_url` and the PostgreSQL ones: tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from shared.catalog import Catalog, open_catalog
from shared.config import CatalogSettings


class FakeClock:
    """A clock the test moves by hand (epoch seconds)."""

    def __init__(self, start: float = 1_700_000_000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> float:
        self.now += seconds
        return self.now


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def catalog(catalog_url: str, clock: FakeClock) -> Iterator[Catalog]:
    """An empty catalog (lease 60 s, 3 attempts) whose clock the test controls."""
    settings = CatalogSettings(url=catalog_url, lease_s=60.0, max_attempts=3)
    with open_catalog(settings, clock=clock) as opened:
        yield opened
