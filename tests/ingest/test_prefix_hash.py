"""The whole-log sha256 hashed while chunks arrive: out of order, duplicates, restarts."""

from __future__ import annotations

import hashlib
import os
import random
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import ingest.prefix_hash as prefix_hash_module
from ingest.prefix_hash import MAX_HELD, PrefixHash, hash_file
from ingest.staging import Staging
from tests.ingest.client import read_chunks, upload_ref
from tests.ingest.conftest import Fleet

CHUNK = 4096
UP = ("car-a", "log-1", "cd" * 32)


def log_bytes(n_chunks: int, tail: int = 1000, seed: int = 0) -> bytes:
    return random.Random(seed).randbytes(n_chunks * CHUNK + tail)


def chunk(data: bytes, index: int) -> bytes:
    return data[index * CHUNK : (index + 1) * CHUNK]


def put(staging: Staging, data: bytes, index: int) -> bool:
    part = chunk(data, index)
    digest = hashlib.sha256(part).hexdigest()
    return staging.write_chunk(*UP, index, part, digest, chunk_size=CHUNK)


def n_chunks(data: bytes) -> int:
    return -(-len(data) // CHUNK)


@pytest.mark.parametrize("prefix_hash", [True, False])
def test_the_hash_equals_hashlibs_over_the_file_for_chunks_out_of_order_with_duplicates(
    tmp_path: Path, prefix_hash: bool
) -> None:
    data = log_bytes(40)
    order = list(range(n_chunks(data)))
    random.Random(1).shuffle(order)
    staging = Staging(tmp_path, prefix_hash=prefix_hash)
    try:
        with ThreadPoolExecutor(4) as pool:
            stored = list(pool.map(lambda i: put(staging, data, i), order + order[:10]))
        assert sum(stored) == len(order)  # the duplicates stored nothing
        file_digest = hashlib.sha256(staging.data_path(*UP).read_bytes()).hexdigest()
        assert file_digest == hashlib.sha256(data).hexdigest()
        assert staging.log_sha256(*UP, len(data)) == file_digest
    finally:
        staging.close()


@pytest.mark.parametrize("prefix_hash", [True, False])
def test_with_a_gap_the_hash_is_none_until_the_gap_fills(tmp_path: Path, prefix_hash: bool) -> None:
    data = log_bytes(6)
    staging = Staging(tmp_path, prefix_hash=prefix_hash)
    try:
        for index in (0, 1, 3, 4, 5, 6):
            put(staging, data, index)
        assert staging.log_sha256(*UP, len(data)) is None
        put(staging, data, 2)
        assert staging.log_sha256(*UP, len(data)) == hashlib.sha256(data).hexdigest()
    finally:
        staging.close()


def test_after_a_restart_mid_upload_the_hash_is_recomputed_from_the_file(tmp_path: Path) -> None:
    data = log_bytes(12)
    staging = Staging(tmp_path, prefix_hash=True)
    for index in (5, 0, 1, 2, 9, 7):
        put(staging, data, index)
    staging.close()
    restarted = Staging(tmp_path, prefix_hash=True)
    try:
        for index in range(n_chunks(data)):
            put(restarted, data, index)
        assert restarted.log_sha256(*UP, len(data)) == hashlib.sha256(data).hexdigest()
    finally:
        restarted.close()


def test_other_bytes_than_the_claimed_log_give_another_hash(tmp_path: Path) -> None:
    data = log_bytes(5)
    other = bytearray(data)
    other[3 * CHUNK + 7] ^= 0xFF
    staging = Staging(tmp_path, prefix_hash=True)
    try:
        for index in range(n_chunks(data)):
            put(staging, bytes(other), index)
        digest = staging.log_sha256(*UP, len(data))
        assert digest == hashlib.sha256(other).hexdigest() != hashlib.sha256(data).hexdigest()
    finally:
        staging.close()


def test_a_prefix_hash_holds_at_most_max_held_chunks_ahead_and_reads_the_rest_back(
    tmp_path: Path,
) -> None:
    data = os.urandom(CHUNK * (MAX_HELD + 6))
    path = tmp_path / "data"
    path.write_bytes(data)
    prefix = PrefixHash(path)
    for index in range(1, MAX_HELD + 6):  # all ahead of the missing first chunk
        assert not prefix.add(index * CHUNK, CHUNK, chunk(data, index))
    assert sum(1 for _, held in prefix._ahead.values() if held is not None) == MAX_HELD
    assert prefix.advance() == 0
    assert prefix.add(0, CHUNK, chunk(data, 0))
    assert prefix.hexdigest(len(data)) == hashlib.sha256(data).hexdigest()
    assert prefix._held == 0


def test_adds_racing_an_advance_hash_every_byte_once(tmp_path: Path) -> None:
    data = os.urandom(CHUNK * 64)
    path = tmp_path / "data"
    path.write_bytes(data)
    prefix = PrefixHash(path)
    stop = threading.Event()

    def hasher() -> None:
        while not stop.is_set():
            prefix.advance()

    thread = threading.Thread(target=hasher)
    thread.start()
    try:
        for index in range(64):
            prefix.add(index * CHUNK, CHUNK, chunk(data, index))
            prefix.add(index * CHUNK, CHUNK)  # a duplicate note, as a commit may add
    finally:
        stop.set()
        thread.join()
    assert prefix.hexdigest(len(data)) == hashlib.sha256(data).hexdigest()


def test_a_log_sent_out_of_order_commits_with_prefix_hashing_on(
    make_fleet: Callable[..., Fleet], good_log: Path
) -> None:
    fleet = make_fleet(prefix_hash=True, min_chunk_bytes=1024)  # many chunks
    up = fleet.uploader("car-a")
    ref = upload_ref(good_log, 1024)
    parts = list(read_chunks(good_log, 1024))
    random.Random(2).shuffle(parts)
    for index, part in parts + parts[:3]:
        up.chunk("log-1", ref, index, part)
    reply = up.commit("log-1", ref)
    assert reply.state == "committed"
    record = fleet.catalog.get_log("car-a", "log-1")
    assert record is not None
    assert record.sha256 == ref.log_sha256


def test_hashing_a_file_by_blocks_covers_every_block_and_the_tail(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(prefix_hash_module, "BLOCK", 4096)
    data = random.Random(3).randbytes(5 * 4096 + 123)
    path = tmp_path / "data"
    path.write_bytes(data + b"beyond the size hashed")
    assert hash_file(path, len(data)) == hashlib.sha256(data).hexdigest()
    assert hash_file(path, 0) == hashlib.sha256(b"").hexdigest()
    with pytest.raises(OSError, match="shorter"):
        hash_file(path, len(data) + 1000)
