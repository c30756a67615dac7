"""Group commit in staging: acks never precede durability, concurrent chunks share fsyncs.

The staging takes its ``fsync`` as a parameter; the tests pass one that counts calls and keeps,
at each call, a copy of the file as it is then: the copy is what a power cut right after that
fsync would leave on disk. A chunk acknowledged (``write_chunk`` returned) must be in those
copies; a crash before the barrier must lose only chunks never acknowledged.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from pathlib import Path

import pytest

from ingest.group_commit import GroupCommit
from ingest.staging import _RECORD, DATA, JOURNAL, Staging
from tests.waiting import wait_until

SHA = "cd" * 32
UP = ("car-a", "log-1", SHA)
SIZE = 4096


def chunk(index: int) -> bytes:
    return bytes([index % 251]) * SIZE


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class DurableModel:
    """An fsync that records each call and what it made durable (a copy of the file)."""

    def __init__(self, gate: threading.Event | None = None, fail_at: int | None = None) -> None:
        self.calls: list[str] = []
        self.durable: dict[str, bytes] = {}
        self.gate = gate
        self.fail_at = fail_at
        self.first_called = threading.Event()
        self.problems: list[str] = []
        self._lock = threading.Lock()
        self._taken = 0
        self._newest: dict[str, int] = {}

    def __call__(self, fd: int) -> None:
        name = os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
        with self._lock:
            number = len(self.calls)
            self.calls.append(name)
        if number == 0:
            self.first_called.set()
            if self.gate is not None:
                assert self.gate.wait(10)
        if self.fail_at is not None and number >= self.fail_at:
            raise OSError(5, "simulated power cut")  # nothing from here on is durable
        # Taken as the call starts: every write made before it is in the copy, and the
        # fdatasync below makes at least that durable (writes racing it may be missing here,
        # which only makes the model stricter). Copies are numbered in the order taken, so a
        # slower fsync cannot put an older copy over a newer one.
        with self._lock:
            copy = Path(os.readlink(f"/proc/self/fd/{fd}")).read_bytes()
            self._taken += 1
            taken = self._taken
        os.fdatasync(fd)
        with self._lock:
            if taken < self._newest.get(name, 0):
                return
            self._newest[name] = taken
            self.durable[name] = copy
            if name == JOURNAL:  # a record may only be durable once its bytes are
                data = self.durable.get(DATA, b"")
                for offset, length, digest in records(copy):
                    if hashlib.sha256(data[offset : offset + length]).digest() != digest:
                        self.problems.append(f"record for {offset} durable before its bytes")


def records(journal: bytes) -> list[tuple[int, int, bytes]]:
    """The (offset, length, sha256) of each whole record of a journal."""
    size = _RECORD.size + 4
    return [_RECORD.unpack_from(journal, i) for i in range(0, len(journal) - size + 1, size)]


def write(staging: Staging, index: int) -> bool:
    data = chunk(index)
    return staging.write_chunk(*UP, index, data, sha(data), chunk_size=SIZE)


def test_chunks_written_while_a_flush_runs_share_the_next_flush(tmp_path: Path) -> None:
    gate = threading.Event()
    fsync = DurableModel(gate)
    staging = Staging(tmp_path, fsync=fsync)
    first = threading.Thread(target=write, args=(staging, 0))
    first.start()
    assert fsync.first_called.wait(10)  # chunk 0's flush is running (held at the gate)
    others = [threading.Thread(target=write, args=(staging, i)) for i in range(1, 8)]
    for t in others:
        t.start()
    wait_until(lambda: staging.queued(*UP) == 7, timeout_s=10.0)
    assert staging.held(*UP, SIZE) == []  # nothing durable yet, so nothing held or acked
    assert all(t.is_alive() for t in [first, *others])
    gate.set()
    for t in [first, *others]:
        t.join(10)
    # chunk 0's data flush, then one data flush for the 7 written while it ran: 2, not 8. The
    # 7 then reach the journal barrier one by one as they wake, so they share its flushes too,
    # in one batch or a few.
    assert fsync.calls[0] == DATA
    assert fsync.calls.count(DATA) == 2
    assert 1 <= fsync.calls.count(JOURNAL) <= 8
    stats = staging.flush_stats()
    assert (stats.data.flushes, stats.data.items, stats.data.largest_batch) == (2, 8, 7)
    assert stats.journal.items == 8
    assert stats.journal.flushes == fsync.calls.count(JOURNAL)
    assert fsync.problems == []
    assert staging.held(*UP, SIZE) == list(range(8))
    assert staging.seal(*UP).path.read_bytes() == b"".join(chunk(i) for i in range(8))


@pytest.mark.parametrize("group_commit", [True, False], ids=["grouped", "ungrouped"])
def test_an_acknowledged_chunk_is_always_in_what_a_power_cut_would_leave(
    tmp_path: Path, group_commit: bool
) -> None:
    fsync = DurableModel()
    staging = Staging(tmp_path, fsync=fsync, group_commit=group_commit)
    problems: list[str] = []

    def worker(indexes: range) -> None:
        for index in indexes:
            assert write(staging, index)
            # acknowledged now: its bytes and its record must already be durable
            data, journal = fsync.durable.get(DATA, b""), fsync.durable.get(JOURNAL, b"")
            if data[index * SIZE : (index + 1) * SIZE] != chunk(index):
                problems.append(f"chunk {index} acked before its bytes were durable")
            if index not in held_in(tmp_path, journal):
                problems.append(f"chunk {index} acked before its record was durable")

    threads = [threading.Thread(target=worker, args=(range(w, 64, 8),)) for w in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert problems == []
    assert fsync.problems == []  # no record was durable before its chunk's bytes
    assert staging.held(*UP, SIZE) == list(range(64))
    if not group_commit:  # a data and a journal flush for each chunk
        assert (fsync.calls.count(DATA), fsync.calls.count(JOURNAL)) == (64, 64)
        return
    stats = staging.flush_stats()
    assert stats.data.items == stats.journal.items == 64
    assert fsync.calls.count(DATA) == stats.data.flushes
    assert fsync.calls.count(JOURNAL) == stats.journal.flushes


def held_in(root: Path, journal: bytes) -> list[int]:
    """The chunks a staging restarted on ``journal`` alone holds (in a scratch copy)."""
    scratch = root.parent / f"{root.name}-scratch-{threading.get_ident()}-{time.monotonic_ns()}"
    directory = scratch / UP[0] / UP[1] / UP[2]
    directory.mkdir(parents=True)
    (directory / DATA).write_bytes(b"")
    (directory / JOURNAL).write_bytes(journal)
    restarted = Staging(scratch)
    try:
        return restarted.held(*UP, SIZE)
    finally:
        restarted.close()


def test_a_power_cut_before_the_barrier_loses_only_unacknowledged_chunks(
    tmp_path: Path,
) -> None:
    fsync = DurableModel(fail_at=6)  # the 7th fsync and all later ones fail: the machine is off
    live = tmp_path / "live"
    staging = Staging(live, fsync=fsync)
    acked: set[int] = set()
    refused: set[int] = set()
    lock = threading.Lock()

    def worker(indexes: range) -> None:
        for index in indexes:
            try:
                write(staging, index)
            except OSError:
                with lock:
                    refused.add(index)
                return
            with lock:
                acked.add(index)

    threads = [threading.Thread(target=worker, args=(range(w, 32, 4),)) for w in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert acked
    assert refused
    # After the cut the disk holds what the last successful fsync of each file made durable.
    disk = tmp_path / "after-cut"
    directory = disk / UP[0] / UP[1] / UP[2]
    directory.mkdir(parents=True)
    (directory / DATA).write_bytes(fsync.durable[DATA])
    (directory / JOURNAL).write_bytes(fsync.durable[JOURNAL])
    restarted = Staging(disk)
    held = restarted.held(*UP, SIZE)
    assert set(held) == acked  # every acked chunk survives; nothing unacked is claimed held
    bytes_on_disk = (directory / DATA).read_bytes()
    for index in held:
        assert bytes_on_disk[index * SIZE : (index + 1) * SIZE] == chunk(index)
    for index in sorted(refused):  # the agent resends what was never acknowledged
        assert write(restarted, index)
    assert set(restarted.held(*UP, SIZE)) == acked | refused


def test_a_failed_flush_fails_every_chunk_of_its_batch_and_the_next_batch_starts_afresh() -> None:
    attempts: list[list[int]] = []
    gate = threading.Event()
    started = threading.Event()

    def flush(batch: list[int]) -> None:
        attempts.append(sorted(batch))
        if len(attempts) == 1:
            started.set()
            assert gate.wait(10)
        if len(attempts) == 2:
            raise OSError(5, "disk error")

    barrier: GroupCommit[int] = GroupCommit(flush)
    outcomes: dict[int, str] = {}

    def commit(item: int) -> None:
        try:
            barrier.commit(item)
            outcomes[item] = "durable"
        except OSError:
            outcomes[item] = "failed"

    first = threading.Thread(target=commit, args=(0,))
    first.start()
    assert started.wait(10)
    batch = [threading.Thread(target=commit, args=(i,)) for i in (1, 2, 3)]
    for t in batch:
        t.start()
    wait_until(lambda: barrier.queued == 3, timeout_s=10.0)
    gate.set()
    for t in [first, *batch]:
        t.join(10)
    commit(4)
    assert attempts == [[0], [1, 2, 3], [4]]
    assert outcomes == {0: "durable", 1: "failed", 2: "failed", 3: "failed", 4: "durable"}
    assert (barrier.stats.flushes, barrier.stats.failed_flushes) == (3, 1)


@pytest.mark.parametrize("count", [1, 4])
def test_chunks_sent_one_at_a_time_each_get_their_own_durable_flush(
    tmp_path: Path, count: int
) -> None:
    fsync = DurableModel()
    staging = Staging(tmp_path, fsync=fsync)
    for index in range(count):
        assert write(staging, index)
        assert index in held_in(tmp_path, fsync.durable[JOURNAL])
    assert fsync.calls == [DATA, JOURNAL] * count


def test_with_two_flushers_a_second_batch_flushes_while_the_first_runs() -> None:
    gate = threading.Event()
    running: list[list[int]] = []
    lock = threading.Lock()

    def flush(batch: list[int]) -> None:
        with lock:
            running.append(sorted(batch))
        assert gate.wait(10)

    barrier: GroupCommit[int] = GroupCommit(flush, max_flushers=2)
    threads = [threading.Thread(target=barrier.commit, args=(0,))]
    threads[0].start()
    wait_until(lambda: len(running) == 1, timeout_s=10.0)
    threads.append(threading.Thread(target=barrier.commit, args=(1,)))
    threads[1].start()
    wait_until(lambda: len(running) == 2, timeout_s=10.0)  # not held back by the first flush
    threads.append(threading.Thread(target=barrier.commit, args=(2,)))
    threads[2].start()
    wait_until(lambda: barrier.queued == 1, timeout_s=10.0)  # a third waits: two flushes at most
    gate.set()
    for t in threads:
        t.join(10)
    assert running == [[0], [1], [2]]
    assert barrier.stats.flushes == 3
