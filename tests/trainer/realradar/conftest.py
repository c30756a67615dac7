"""Fixtures: the shared tiny simulated data folder (for ``visc eval flow`` on a real-tuned run)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.trainer.data.drives import shared_data


@pytest.fixture(scope="session")
def sim_data(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> Path:
    """Two logs (copies of one 3 s urban drive) with truth, depth and label shards.

    The xdist worker id is read from the config, so the fixture also works with ``-p no:xdist``.
    """
    worker = getattr(request.config, "workerinput", {}).get("workerid", "master")
    return shared_data(tmp_path_factory, worker)
