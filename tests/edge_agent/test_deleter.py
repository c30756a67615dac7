"""The deleter's eviction policy: committed first, never un-uploaded unless allowed."""

from __future__ import annotations

from pathlib import Path

from edge_agent.deleter import Deleter
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState
from tests.edge_agent.logs import write_log


def fill(spool: Spool, tmp_path: Path, states: list[str]) -> list[SpoolLogState]:
    out = []
    for i, state in enumerate(states):
        added = spool.add_file(write_log(tmp_path / f"{i}.mcap", seconds=0.2, seed=i))
        out.append(spool.update(added.log, state=state))
    return out


def drain(deleter: Deleter) -> list[str]:
    evicted = []
    while (result := deleter.step()).outcome == "evicted":
        assert result.log is not None
        evicted.append(result.log)
    return evicted


def test_under_quota_nothing_is_evicted(spool: Spool, tmp_path: Path) -> None:
    fill(spool, tmp_path, ["committed", "recorded"])
    deleter = Deleter(spool, quota_bytes=spool.usage_bytes())
    assert deleter.step().outcome == "ok"
    assert len(spool.entries()) == 2


def test_committed_go_first_oldest_first_then_quarantined(spool: Spool, tmp_path: Path) -> None:
    logs = fill(spool, tmp_path, ["recorded", "quarantined", "committed", "uploading", "committed"])
    deleter = Deleter(spool, quota_bytes=1)
    evicted = drain(deleter)
    assert evicted == [logs[2].log, logs[4].log, logs[1].log]
    assert {s.log for s in spool.entries()} == {logs[0].log, logs[3].log}


def test_a_full_spool_never_drops_unuploaded_logs_and_says_full(
    spool: Spool, tmp_path: Path
) -> None:
    logs = fill(spool, tmp_path, ["recorded", "uploading", "rejected", "committed"])
    deleter = Deleter(spool, quota_bytes=1)
    assert drain(deleter) == [logs[3].log]
    result = deleter.step()
    assert result.outcome == "full"
    assert deleter.full.is_set()
    assert len(spool.entries()) == 3
    # room again (the operator raised the quota): the pause ends
    deleter.quota = spool.usage_bytes()
    assert deleter.step().outcome == "ok"
    assert not deleter.full.is_set()


def test_operator_may_allow_evicting_unuploaded_logs_pinned_last(
    spool: Spool, tmp_path: Path
) -> None:
    logs = fill(spool, tmp_path, ["recorded", "committed", "uploading"])
    spool.update(logs[0].log, pinned=True)
    part = spool.recording / "dead.mcap.part"
    part.write_bytes(b"x" * 10)
    broken = spool.set_aside(part, "test")
    deleter = Deleter(spool, quota_bytes=1, allow_evict_unuploaded=True)
    assert drain(deleter) == [logs[1].log, logs[2].log, logs[0].log, broken.name]
    assert spool.entries() == []


def test_the_log_being_uploaded_is_never_evicted(spool: Spool, tmp_path: Path) -> None:
    logs = fill(spool, tmp_path, ["committed", "committed"])
    assert spool.claim(logs[0].log)
    deleter = Deleter(spool, quota_bytes=1)
    assert drain(deleter) == [logs[1].log]
    assert deleter.step().outcome == "full"
