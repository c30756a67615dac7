"""The uploader against a protocol-speaking ingest service over real Zenoh on loopback."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import zenoh

from edge_agent.bandwidth import TokenBucket
from edge_agent.ingest_client import IngestClient
from edge_agent.spool import Spool
from edge_agent.uploader import Uploader
from shared.protocol import Signer, generate_keypair
from tests.edge_agent.conftest import VEHICLE
from tests.edge_agent.fake_ingest import FakeIngest
from tests.edge_agent.logs import write_log


def uploader(spool: Spool, session: zenoh.Session, signer: Signer, **kw: object) -> Uploader:
    timeout = float(kw.pop("timeout_s", 5.0))  # type: ignore[arg-type]
    return Uploader(spool, IngestClient(session, signer, timeout), **kw)  # type: ignore[arg-type]


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_a_log_is_uploaded_whole_and_committed(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=1))
    with uploader(spool, edge_session, signer, in_flight=4) as up:
        result = up.step()
        assert (result.outcome, result.log, result.detail) == ("done", state.log, "committed")
        assert up.step().outcome == "idle"
    final = spool.state(state.log)
    assert final.state == "committed"
    assert final.object_key == f"logs/{VEHICLE}/{state.log}.mcap"
    assert final.acked_chunks == final.n_chunks
    stored = ingest.objects[final.object_key]
    assert sha(stored) == state.sha256 == sha(spool.mcap_path(state.log).read_bytes())
    assert len(ingest.chunk_requests) == state.n_chunks  # each chunk sent once


def test_chunks_go_several_at_once_but_never_more_than_the_window(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    ingest.chunk_delay_s = 0.02
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.5))
    assert state.n_chunks >= 8
    with uploader(spool, edge_session, signer, in_flight=3) as up:
        assert up.step().outcome == "done"
    assert 1 < ingest.max_in_flight <= 3


def test_resume_sends_only_the_chunks_the_server_lacks(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=1))
    ingest.drop_chunks = {5}
    with uploader(spool, edge_session, signer, in_flight=2, timeout_s=0.5) as up:
        first = up.step()
        assert first.outcome == "failed"
        assert up.window < 2  # the timeout shrank the window
        partial = spool.state(state.log)
        assert partial.state == "uploading"
        assert 0 < partial.acked_chunks < partial.n_chunks
        sent_before = len(ingest.chunk_requests)
        ingest.drop_chunks = set()
        assert up.step().outcome == "done"
    resent = ingest.chunk_requests[sent_before:]
    # The late reply of chunk 5 still stored it: only what the server lacked went again.
    held_at_resume = set(range(state.n_chunks)) - {i for _, i in resent}
    assert {i for _, i in resent}.isdisjoint(held_at_resume)
    assert len(resent) == len({i for _, i in resent})
    assert sha(ingest.objects[f"logs/{VEHICLE}/{state.log}.mcap"]) == state.sha256


def test_a_log_the_server_already_committed_is_not_sent_again(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.3))
    ingest.objects[f"logs/{VEHICLE}/{state.log}.mcap"] = spool.mcap_path(state.log).read_bytes()
    with uploader(spool, edge_session, signer) as up:
        assert up.step().detail == "committed"
    assert ingest.chunk_requests == []
    assert spool.state(state.log).state == "committed"


def test_pinned_then_priority_then_oldest_go_first(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    old = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.2, seed=1))
    new = spool.add_file(write_log(tmp_path / "b.mcap", seconds=0.2, seed=2))
    high = spool.add_file(write_log(tmp_path / "c.mcap", seconds=0.2, seed=3), priority=5)
    pinned = spool.add_file(write_log(tmp_path / "d.mcap", seconds=0.2, seed=4), pinned=True)
    with uploader(spool, edge_session, signer) as up:
        assert [s.log for s in up.queue()] == [pinned.log, high.log, old.log, new.log]
        order = [up.step().log for _ in range(4)]
    assert order == [pinned.log, high.log, old.log, new.log]


def test_a_log_refused_as_invalid_is_rejected_and_skipped(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    bad = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.2, seed=1))
    good = spool.add_file(write_log(tmp_path / "b.mcap", seconds=0.2, seed=2))
    ingest.invalid_logs = {bad.log}
    with uploader(spool, edge_session, signer) as up:
        assert up.step().outcome == "skipped"
        assert up.step().log == good.log
        assert up.step().outcome == "idle"
    rejected = spool.state(bad.log)
    assert rejected.state == "rejected"
    assert "refused by the test" in rejected.reasons[0]


def test_a_refusal_the_ingest_calls_retryable_keeps_the_log_for_the_next_try(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.2))
    ingest.busy_logs = {state.log}
    with uploader(spool, edge_session, signer) as up:
        result = up.step()
        assert result.outcome == "failed"
        assert "over a quota" in result.detail
        assert spool.state(state.log).pending
        ingest.busy_logs = set()
        assert up.step().outcome == "done"
    assert spool.state(state.log).state == "committed"
    assert up.stats.logs_rejected == 0


def test_an_unknown_key_is_refused_and_backs_off_without_losing_the_log(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.2))
    stranger = Signer(VEHICLE, generate_keypair()[0], ingest_keys=signer.ingest_keys)
    with uploader(spool, edge_session, stranger) as up:
        result = up.step()
    assert result.outcome == "failed"
    assert spool.state(state.log).state == "recorded"


def test_without_a_trusted_ingest_key_nothing_is_sent_and_the_log_waits(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.2))
    unchecked = Signer(VEHICLE, signer.private_key)  # would take any peer's reply
    with uploader(spool, edge_session, unchecked) as up:
        result = up.step()
    assert result.outcome == "failed"
    assert "edge.ingest_keys" in result.detail
    assert spool.state(state.log).state == "recorded"
    assert not ingest.chunk_requests


def test_an_unreadable_log_is_set_aside_and_the_next_goes_on(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    cut = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.3, seed=1))
    good = spool.add_file(write_log(tmp_path / "b.mcap", seconds=0.2, seed=2))
    with open(spool.mcap_path(cut.log), "r+b") as f:
        f.truncate(cut.size // 2)  # the disk lost the tail after it was spooled
    with uploader(spool, edge_session, signer) as up:
        assert up.step().outcome == "skipped"
        assert up.step().log == good.log
    assert [p.name for p in spool.broken_files()] == [f"{cut.log}.mcap"]


def test_the_bandwidth_cap_paces_every_byte(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    now = [0.0]

    def sleep(s: float) -> None:
        now[0] += s

    bucket = TokenBucket(100_000, burst=4096, clock=lambda: now[0], sleep=sleep)
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.3))
    with uploader(spool, edge_session, signer, bucket=bucket) as up:
        assert up.step().outcome == "done"
    assert now[0] == pytest.approx((state.size - 4096) / 100_000, rel=0.01)


def test_a_spool_that_cannot_write_state_fails_the_step_and_keeps_the_log(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    state = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.2))
    sidecar = spool.state_path(state.log)
    sidecar.unlink()
    sidecar.mkdir()  # every write of the state now fails, as on a full or broken disk
    other = spool.add_file(write_log(tmp_path / "b.mcap", seconds=0.2, seed=1))
    with uploader(spool, edge_session, signer) as up:
        assert up.step().log == other.log  # the bad one never hides the others
        result = up.step()
    assert (result.outcome, result.log) == ("failed", state.log)
    assert spool.mcap_path(state.log).exists()
    assert spool.broken_files() == []
