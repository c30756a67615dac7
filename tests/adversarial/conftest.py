"""One site (router, ingest service, vehicles) for the whole attack module: the attacks land on
the same running services one after another, as they would in the field."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.adversarial.site import Site


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    running = Site(tmp_path_factory.mktemp("site"))
    try:
        yield running
    finally:
        running.close()
