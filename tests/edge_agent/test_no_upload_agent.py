"""The agent in the no-upload fleet mode, in-process over real Zenoh: no uploader, the spool is a
ring (a full spool evicts the oldest log instead of pausing the recorder), telemetry says so."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import zenoh

from edge_agent.agent import EdgeAgent
from edge_agent.settings import EdgeSettings
from edge_agent.sources import ReplaySource
from shared.protocol import Signer
from shared.retry import RetryPolicy
from shared.transport.keys import fleet_key
from tests.edge_agent.conftest import CHUNK, VEHICLE
from tests.edge_agent.fake_ingest import FakeIngest
from tests.edge_agent.logs import write_log
from tests.waiting import wait_until


def test_a_no_upload_agent_records_a_whole_drive_into_a_small_spool_and_sends_no_log(
    tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    drive = write_log(tmp_path / "drive.mcap", seconds=3)
    quota = drive.stat().st_size // 3
    settings = EdgeSettings.model_validate(
        {"vehicle": VEHICLE, "chunk_size": CHUNK, "segment_s": 0.5, "flush_s": 0.1,
         "telemetry_s": 0.1, "quota_bytes": quota, "uploads": False}
    )  # fmt: skip
    agent = EdgeAgent(settings, tmp_path / "spool", edge_session, signer, ReplaySource([drive]),
                      retry=RetryPolicy(initial_s=0.05, max_delay_s=0.2))  # fmt: skip
    assert agent.deleter.allow_evict_unuploaded  # none will ever be uploaded: the oldest go
    reports: list[dict[str, object]] = []
    subscriber = edge_session.declare_subscriber(
        fleet_key(VEHICLE, "telemetry"), lambda s: reports.append(json.loads(s.payload.to_bytes()))
    )
    thread = threading.Thread(target=agent.run)
    thread.start()
    try:
        wait_until(lambda: agent.online.is_set(), message="the agent online")
        assert agent.recorder is not None
        wait_until(lambda: agent.recorder.segments >= 6, message="the drive recorded")  # type: ignore[union-attr]
        wait_until(lambda: agent.spool.usage_bytes() <= quota, message="the quota met")
        wait_until(lambda: len(reports) >= 3, message="telemetry")
        names = [d.name for d in agent.daemons()]
        assert "uploader" not in names
        assert "telemetry" in names
    finally:
        agent.stop.set()
        thread.join(30)
        subscriber.undeclare()
    assert not thread.is_alive()
    assert agent.recorder.dropped == 0  # never paused: the spool made room
    assert len(agent.spool.entries()) < agent.recorder.segments  # the oldest were evicted
    assert all(s.state == "recorded" for s in agent.spool.entries())
    assert (ingest.chunk_requests, ingest.commits, ingest.uploads) == ([], 0, {})
    assert reports[-1]["uploads"] is False
    assert reports[-1]["bytes_uploaded"] == 0
