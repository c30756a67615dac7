"""Fixtures of the supervision tests."""

from __future__ import annotations

import pytest

from tests.supervision.drives import Drive, shared_drive


@pytest.fixture(scope="session")
def drive(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Drive:
    """The shared simulated drone drive."""
    return shared_drive(tmp_path_factory, worker_id)
