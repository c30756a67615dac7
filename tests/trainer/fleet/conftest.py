"""Fixtures of the fleet trainer's tests: a catalog (SQLite or PostgreSQL), a store (file or
the S3 endpoint), and tiny labelled logs registered through the real catalog API.

Every log is a copy of the trainer's shared 3 s simulated drive with its oracle label shard
(tests/trainer/data/drives.py), stored under its own keys, so a fleet of any size costs one
simulation per test session.
"""

from __future__ import annotations

import dataclasses
import io
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from shared.catalog import DEFAULT_LABELER_VERSION, Catalog, LogRecord, open_catalog
from shared.config import CatalogSettings, StoreSettings
from shared.ids import sha256_file
from shared.labels import LabelShard, read_shard, write_shard
from shared.protocol import load_private_key
from shared.releases import write_signing_key
from shared.store import ObjectStore, label_key, log_key, open_store
from tests.trainer.data.drives import shared_data
from trainer.data import find_logs
from trainer.fleet import FleetRunner, FleetSection, hash_fraction

VEHICLE_KEY = "1f" * 32
MODEL = "radar-flow"
# A tiny, fast round: a fixed budget of 2 steps, few points per cloud.
FAST: dict[str, Any] = {"steps": 2, "batch_size": 4, "max_points": 64, "device": "cpu"}


@pytest.fixture
def catalog(catalog_url: str) -> Iterator[Catalog]:
    with open_catalog(CatalogSettings(url=catalog_url)) as opened:
        yield opened


@pytest.fixture(params=["file", "s3"])
def store_settings(request: pytest.FixtureRequest, tmp_path: Path) -> StoreSettings:
    if request.param == "file":
        return StoreSettings(backend="file", root=tmp_path / "store")
    make: Callable[..., StoreSettings] = request.getfixturevalue("s3_settings")
    return make()


@pytest.fixture
def store(store_settings: StoreSettings) -> Iterator[ObjectStore]:
    with open_store(store_settings) as opened:
        yield opened


@pytest.fixture
def file_store(tmp_path: Path) -> Iterator[ObjectStore]:
    with open_store(StoreSettings(backend="file", root=tmp_path / "store")) as opened:
        yield opened


@pytest.fixture(scope="session")
def drive(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> tuple[Path, Path]:
    """The simulated drive's ``.mcap`` and its label shard."""
    first = find_logs(shared_data(tmp_path_factory, worker_id))[0]
    return first.mcap, first.labels


@pytest.fixture
def private_key(tmp_path: Path) -> bytes:
    return load_private_key(write_signing_key(tmp_path / "model.key")[0])


def add_logs(
    catalog: Catalog,
    store: ObjectStore,
    drive: tuple[Path, Path],
    names: Sequence[tuple[str, str]],
    labeler_version: str = DEFAULT_LABELER_VERSION,
) -> None:
    """Store and register each ``(vehicle, log)`` with labels of ``labeler_version``."""
    mcap, shard_file = drive
    sha = sha256_file(mcap)
    shard = read_shard(shard_file)
    for vehicle, log in names:
        catalog.add_vehicle(vehicle, VEHICLE_KEY)
        key = log_key(vehicle, log)
        store.put_file(key, mcap, sha256=sha)
        catalog.register_log(
            LogRecord(
                vehicle_id=vehicle, log_id=log, object_key=key, sha256=sha,
                size_bytes=mcap.stat().st_size, duration_s=3.0, start_ns=0,
                end_ns=3_000_000_000,
            )
        )  # fmt: skip
        labels = label_key(labeler_version, vehicle, log)
        mine = dataclasses.replace(shard, log_id=log, vehicle_id=vehicle)
        store.put_bytes(labels, shard_bytes(mine))
        catalog.record_labels(vehicle, log, labeler_version, labels, {"pairs": 29})


def shard_bytes(shard: LabelShard) -> bytes:
    """The shard's file content."""
    with tempfile.TemporaryDirectory() as scratch:
        return write_shard(Path(scratch) / f"{shard.log_id}.labels.npz", shard).read_bytes()


def names(count: int, start: int = 0) -> list[tuple[str, str]]:
    """``(car-a|car-b, log-NNN)`` pairs."""
    return [("car-a" if i % 2 else "car-b", f"log-{i:03d}") for i in range(start, start + count)]


def fraction_holding_out(logs: Sequence[tuple[str, str]], count: int) -> float:
    """A held-out fraction under which exactly ``count`` of ``logs`` are held out."""
    ranked = sorted(hash_fraction(f"{v}/{log}") for v, log in logs)
    return (ranked[count - 1] + ranked[count]) / 2


def runner(
    catalog: Catalog, store: ObjectStore, key: bytes, work: Path, **settings: Any
) -> FleetRunner:
    """A runner of model ``radar-flow`` with the fast settings and ``settings``."""
    return FleetRunner(
        catalog, store, model=MODEL, private_key=key,
        settings=FleetSection(**(FAST | settings)), work_dir=work, stream=io.StringIO(),
    )  # fmt: skip
