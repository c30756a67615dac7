"""The local cache: objects from the store (file and S3), checked by sha256 on every use, a
corrupted cached file fetched again, least recently used files evicted under the cap."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from shared.ids import sha256_bytes
from shared.store import ObjectStore
from trainer.fleet import CacheIntegrityError, FleetSettingsError, ObjectCache


def put(store: ObjectStore, key: str, size: int, fill: int) -> str:
    data = bytes([fill]) * size
    store.put_bytes(key, data)
    return sha256_bytes(data)


def test_a_corrupted_cached_file_is_fetched_again(store: ObjectStore, tmp_path: Path) -> None:
    sha = put(store, "logs/car-a/log-1.mcap", 1000, 7)
    cache = ObjectCache(tmp_path / "cache", store, max_bytes=10_000)
    path = cache.get("logs/car-a/log-1.mcap", sha)
    assert path.read_bytes() == bytes([7]) * 1000
    assert cache.fetched == 1
    assert cache.get("logs/car-a/log-1.mcap", sha) == path
    assert cache.fetched == 1
    path.write_bytes(b"\x00" * 1000)  # same size, other bytes
    assert cache.get("logs/car-a/log-1.mcap", sha).read_bytes() == bytes([7]) * 1000
    assert cache.fetched == 2


def test_a_stored_object_that_is_not_the_catalogs_sha256_is_refused(
    file_store: ObjectStore, tmp_path: Path
) -> None:
    put(file_store, "logs/car-a/log-1.mcap", 100, 1)
    cache = ObjectCache(tmp_path / "cache", file_store, max_bytes=10_000)
    with pytest.raises(CacheIntegrityError, match=r"log-1\.mcap"):
        cache.get("logs/car-a/log-1.mcap", sha256_bytes(b"other"))


def test_the_least_recently_used_files_go_first_and_pinned_ones_never(
    file_store: ObjectStore, tmp_path: Path
) -> None:
    shas = {i: put(file_store, f"labels/v1/car-a/log-{i}.npz", 400, i) for i in range(4)}
    cache = ObjectCache(tmp_path / "cache", file_store, max_bytes=1000)
    first = cache.get("labels/v1/car-a/log-0.npz")
    second = cache.get("labels/v1/car-a/log-1.npz")
    os.utime(first, ns=(1, 1))
    os.utime(second, ns=(2, 2))
    cache.release()
    cache.get("labels/v1/car-a/log-1.npz")  # used again: now the most recent
    cache.get("labels/v1/car-a/log-2.npz")  # 1200 > 1000: log-0, the least recent, goes
    assert not first.exists()
    assert second.exists()
    assert cache.size() <= 1000
    # log-1 and log-2 are pinned by this round: a third file cannot fit beside them.
    with pytest.raises(FleetSettingsError, match="cache_max_bytes"):
        cache.get("labels/v1/car-a/log-3.npz")
    cache.release()
    assert cache.get("labels/v1/car-a/log-3.npz").name == shas[3]
    assert cache.size() <= 1000
