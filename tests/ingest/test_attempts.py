"""Commit attempts per upload: counted before a commit runs, forgiven when it ends in an answer
or a transient failure, kept across a crash (a process killed mid-commit leaves its count)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ingest.attempts import UNFINISHED, Attempts, CommitAttempts
from ingest.service import IngestService
from shared.catalog import LogState
from shared.retry import RetryPolicy
from shared.store import quarantine_key
from shared.transport.errors import RemoteRefusedError
from tests.ingest.client import upload_ref
from tests.ingest.conftest import Fleet

SHA = "ab" * 32


def test_a_commit_counts_until_it_is_forgiven_or_cleared(tmp_path: Path) -> None:
    attempts = CommitAttempts(tmp_path / "attempts.sqlite")
    try:
        assert attempts.begin("car-a", "log-1", SHA) == Attempts()
        attempts.failed("car-a", "log-1", SHA, "MemoryError")
        before = attempts.begin("car-a", "log-1", SHA)
        assert before == Attempts(1, "MemoryError")
        assert attempts.get("car-a", "log-1", SHA) == Attempts(2, UNFINISHED)
        attempts.forgive("car-a", "log-1", SHA, before)  # that one failed for a transient reason
        assert attempts.get("car-a", "log-1", SHA) == Attempts(1, "MemoryError")
        assert attempts.get("car-a", "log-2", SHA) == Attempts()  # uploads are counted apart
        attempts.clear("car-a", "log-1", SHA)
        assert attempts.get("car-a", "log-1", SHA) == Attempts()
        first = attempts.begin("car-a", "log-3", SHA)
        attempts.forgive("car-a", "log-3", SHA, first)
        assert attempts.get("car-a", "log-3", SHA) == Attempts()
    finally:
        attempts.close()


def test_an_unfinished_commit_is_still_counted_after_a_restart(tmp_path: Path) -> None:
    attempts = CommitAttempts(tmp_path / "attempts.sqlite")
    attempts.begin("car-a", "log-1", SHA)  # and the process dies here
    attempts.close()
    reopened = CommitAttempts(tmp_path / "attempts.sqlite")
    try:
        assert reopened.get("car-a", "log-1", SHA) == Attempts(1, UNFINISHED)
        assert reopened.prune(older_than_s=3600) == 0
        assert reopened.prune(older_than_s=0, now_s=2e9) == 1  # abandoned uploads are forgotten
        assert reopened.get("car-a", "log-1", SHA) == Attempts()
    finally:
        reopened.close()


def test_commits_that_never_finished_quarantine_the_upload_after_a_restart(
    fleet: Fleet, good_log: Path
) -> None:
    up = fleet.uploader("car-a")
    ref = up.send_missing("log-1", good_log, 32 * 1024)
    limit = fleet.settings.ingest.max_commit_attempts
    for _ in range(limit):  # what `limit` commits killed mid-way (a memory bomb) leave behind
        fleet.service.attempts.begin("car-a", "log-1", ref.log_sha256)
    fleet.service.close()
    restarted = IngestService(fleet.settings, fleet.store, fleet.catalog)
    assert fleet.service_session is not None
    restarted.start(fleet.service_session)
    retrying = fleet.uploader("car-a", policy=RetryPolicy(initial_s=0.05, max_time_s=30.0))
    try:
        reply = retrying.commit("log-1", ref)  # retried until the restarted queryables are seen
    finally:
        restarted.close()
    assert reply.state == "quarantined"
    assert reply.reasons == (f"internal:{UNFINISHED}:{limit} commits failed",)
    assert reply.object_key == quarantine_key("car-a", "log-1")
    record = fleet.catalog.get_log("car-a", "log-1")
    assert record is not None
    assert record.state == LogState.QUARANTINED
    assert fleet.store.get_bytes(reply.object_key) == good_log.read_bytes()  # kept intact


def test_a_good_commit_after_failures_clears_the_count(fleet: Fleet, good_log: Path) -> None:
    up = fleet.uploader("car-a")
    ref = up.send_missing("log-1", good_log, 32 * 1024)
    attempts = fleet.service.attempts
    attempts.begin("car-a", "log-1", ref.log_sha256)  # one commit died before
    assert up.commit("log-1", ref).state == "committed"
    assert attempts.get("car-a", "log-1", upload_ref(good_log, 32 * 1024).log_sha256) == Attempts()


def test_when_quarantining_fails_as_often_again_the_upload_is_refused_for_good(
    fleet: Fleet, good_log: Path
) -> None:
    up = fleet.uploader("car-a")
    ref = up.send_missing("log-1", good_log, 32 * 1024)
    for _ in range(2 * fleet.settings.ingest.max_commit_attempts):
        fleet.service.attempts.begin("car-a", "log-1", ref.log_sha256)
    with pytest.raises(RemoteRefusedError, match="chunks were dropped") as refused:
        up.commit("log-1", ref)
    assert refused.value.retryable is False  # the vehicle stops, and keeps its copy
    assert up.status("log-1", ref).state == "unknown"  # nothing left in staging
    assert fleet.catalog.get_log("car-a", "log-1") is None
