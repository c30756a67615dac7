"""``visc train fleet`` under ``torchrun`` (two gloo processes on CPU): rank 0 prepares the
round, both ranks train together, rank 0 publishes and alone reports; a warm-started second
round trains from the promoted model on both ranks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared.catalog import Catalog, open_catalog
from shared.config import CatalogSettings
from shared.releases import write_signing_key
from shared.store import ObjectStore
from tests.trainer.fleet.conftest import MODEL, add_logs, fraction_holding_out, names
from tests.trainer.fleet.test_command import config_file


@pytest.fixture
def catalog(tmp_path: Path) -> Iterator[Catalog]:
    """SQLite only: the ranks' exchange does not touch the catalog; a torchrun costs 20-30 s."""
    with open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}")) as opened:
        yield opened


def torchrun(config: Path, key: Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "visc", "--config", str(config), "train", "fleet", "--model", MODEL,
           "--key", str(key), "--json"]  # fmt: skip
    env = {**os.environ, "VISC_TRAINER__FLEET__STEPS": "2", "OMP_NUM_THREADS": "1",
           "VISC_TRAINER__FLEET__MAX_REGRESSION": "10"}  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False, env=env)


def test_two_processes_train_one_round_and_rank_0_publishes(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path], tmp_path: Path
) -> None:
    logs = names(4)
    add_logs(catalog, file_store, drive, logs)
    config = config_file(tmp_path, catalog.url, fraction_holding_out(logs, 1))
    key = write_signing_key(tmp_path / "model.key")[0]

    first = torchrun(config, key)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "2 process(es)" in first.stderr
    result = json.loads(first.stdout)  # one document: rank 0 alone reports
    assert result["outcome"] == "promoted"
    assert len(catalog.list_models(MODEL)) == 1

    add_logs(catalog, file_store, drive, names(1, start=4))
    second = torchrun(config, key)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "resumed" in second.stderr  # warm start: the promoted weights as step 0
    again = json.loads(second.stdout)
    assert again["outcome"] == "promoted"
    assert again["summary"]["metrics"]["fleet_baseline_version"] == result["summary"]["candidate"]
