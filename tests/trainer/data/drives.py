"""A tiny simulated data folder shared by the trainer's data, training and evaluation tests.

One 3 s urban drive (2 s standing, then pulling away) is simulated once per test session, even
under xdist (a lock file in the session's shared temp folder), and copied as two logs so that a
split by log has both sides. Each log gets an oracle label shard as its ``.labels.npz`` (a
stand-in for the labeler's, valid per the shard contract).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from shared.labels import write_shard
from sim import make_config, simulate_drive
from tests.session_cache import built_once
from trainer.data import find_logs, oracle_shard, read_radar

SECONDS, SEED = 3.0, 11
LOGS = 2


def _build(root: Path) -> None:
    raw = root / "raw"
    result = simulate_drive(make_config(scenario="urban-car", seconds=SECONDS, seed=SEED), raw)
    data = root / "data"
    for i in range(LOGS):
        folder = data / f"sim-car-{i:03d}"
        folder.mkdir(parents=True)
        stem = f"{result.log}-copy{i}"
        for src in result.mcap.parent.glob(f"{result.log}.*"):
            shutil.copy(src, folder / (stem + src.name.removeprefix(result.log)))
    for files in find_logs(data):
        write_shard(files.labels, oracle_shard(read_radar(files)))


def shared_data(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Path:
    """The data folder (built on first use; other xdist workers of the session wait for it)."""
    return built_once(tmp_path_factory, worker_id, "trainer-drives", _build) / "data"


def one_log(data: Path, folder: Path) -> Path:
    """A data folder holding only the first log of ``data`` (symbolic links, no copies)."""
    first = find_logs(data)[0]
    (folder / first.vehicle).mkdir(parents=True)
    for p in first.mcap.parent.glob(f"{first.log}.*"):
        (folder / first.vehicle / p.name).symlink_to(p)
    return folder
