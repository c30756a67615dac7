"""The whole agent in-process (recorder, deleter, uploader, telemetry) over real Zenoh."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh

from edge_agent.agent import EdgeAgent
from edge_agent.settings import EdgeSettings
from edge_agent.sources import ReplaySource
from shared.errors import UnavailableError
from shared.protocol import Signer
from shared.retry import RetryPolicy
from shared.transport.keys import fleet_key, fleet_selector
from tests.edge_agent.conftest import CHUNK, VEHICLE, client_session
from tests.edge_agent.fake_ingest import FakeIngest
from tests.edge_agent.logs import write_log
from tests.waiting import wait_until


@contextmanager
def running(agent: EdgeAgent) -> Iterator[EdgeAgent]:
    thread = threading.Thread(target=agent.run)
    thread.start()
    try:
        yield agent
    finally:
        agent.stop.set()
        thread.join(30)
        assert not thread.is_alive()


def settings(tmp_path: Path, **kw: object) -> EdgeSettings:
    fields = {"vehicle": VEHICLE, "chunk_size": CHUNK, "segment_s": 0.5, "flush_s": 0.1,
              "telemetry_s": 0.1, "request_timeout_s": 1.0, **kw}  # fmt: skip
    return EdgeSettings.model_validate(fields)


ALIVE = fleet_key(VEHICLE, "alive")


def alive(session: zenoh.Session) -> set[str]:
    replies = session.liveliness().get(fleet_selector("alive"), timeout=2)
    return {str(r.ok.key_expr) for r in replies if r.ok is not None}


FAST_RETRY = RetryPolicy(initial_s=0.05, max_delay_s=0.2)


def test_recorded_segments_are_uploaded_and_committed_ones_evicted_to_fit_the_quota(
    tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    drive = write_log(tmp_path / "drive.mcap", seconds=3)
    quota = drive.stat().st_size // 3
    agent = EdgeAgent(
        settings(tmp_path, quota_bytes=quota),
        tmp_path / "spool",
        edge_session,
        signer,
        ReplaySource([drive]),
        retry=FAST_RETRY,
    )
    reports: list[dict[str, object]] = []
    subscriber = edge_session.declare_subscriber(
        fleet_key(VEHICLE, "telemetry"), lambda s: reports.append(json.loads(s.payload.to_bytes()))
    )
    try:
        with running(agent):
            wait_until(lambda: alive(edge_session) == {ALIVE}, message="the liveliness token")
            assert agent.recorder is not None
            wait_until(lambda: agent.recorder.segments >= 6, message="the drive recorded")  # type: ignore[union-attr]
            uploader = agent.uploader
            assert uploader is not None  # a session was given: online from the start
            wait_until(lambda: not uploader.queue(), message="every segment uploaded")
            wait_until(lambda: agent.spool.usage_bytes() <= quota, message="the quota met")
            wait_until(lambda: any(r["logs_committed"] == 6 for r in reports), message="telemetry")
    finally:
        subscriber.undeclare()
    assert len(ingest.objects) == agent.recorder.segments
    assert all(s.state == "committed" for s in agent.spool.entries())
    last = reports[-1]
    assert last["vehicle"] == VEHICLE
    assert last["bytes_uploaded"] == sum(len(b) for b in ingest.objects.values())
    assert (last["rejected"], last["quarantined"], last["ignored_replies"]) == (0, 0, 0)
    assert agent.recorder.dropped == 0


def test_a_full_spool_of_unuploaded_logs_pauses_recording_and_evicts_nothing(
    tmp_path: Path, endpoint: str, signer: Signer
) -> None:
    drive = write_log(tmp_path / "drive.mcap", seconds=3)
    quota = drive.stat().st_size // 3
    with client_session(endpoint) as session:  # no ingest service answers
        agent = EdgeAgent(
            settings(tmp_path, quota_bytes=quota, request_timeout_s=0.2),
            tmp_path / "spool",
            session,
            signer,
            ReplaySource([drive], realtime=True),  # the deleter looks each second
            retry=FAST_RETRY,
        )
        with running(agent):
            assert agent.recorder is not None
            wait_until(lambda: agent.recorder.dropped > 0, message="recording paused")  # type: ignore[union-attr]
            recorded = {s.log for s in agent.spool.entries()}
        wait_until(
            lambda: ALIVE not in alive(session), message="the token gone with the clean stop"
        )
        assert agent.deleter.full.is_set()
        kept = {s.log for s in agent.spool.entries()}
        assert recorded <= kept  # nothing recorded was evicted
        assert all(s.state == "recorded" for s in agent.spool.entries())
        assert agent.spool.parts() == []  # the open segment was closed on stop


def test_with_evicting_allowed_a_full_spool_drops_the_oldest_unuploaded_log(
    tmp_path: Path, endpoint: str, signer: Signer
) -> None:
    drive = write_log(tmp_path / "drive.mcap", seconds=3)
    quota = drive.stat().st_size // 3
    with client_session(endpoint) as session:
        agent = EdgeAgent(
            settings(
                tmp_path, quota_bytes=quota, request_timeout_s=0.2, allow_evict_unuploaded=True
            ),
            tmp_path / "spool",
            session,
            signer,
            ReplaySource([drive]),
            retry=FAST_RETRY,
        )
        with running(agent):
            assert agent.recorder is not None
            wait_until(lambda: agent.recorder.segments >= 6, message="the drive recorded")  # type: ignore[union-attr]
            wait_until(lambda: agent.spool.usage_bytes() <= quota, message="the quota met")
        assert len(agent.spool.entries()) < agent.recorder.segments
        assert agent.recorder.dropped == 0


def test_offline_the_recorder_runs_at_once_and_the_uploader_starts_when_the_session_opens(
    tmp_path: Path, endpoint: str, signer: Signer, ingest: FakeIngest
) -> None:
    drive = write_log(tmp_path / "drive.mcap", seconds=3)
    network_up = threading.Event()
    attempts: list[bool] = []
    sessions: list[zenoh.Session] = []

    def connect() -> zenoh.Session:
        attempts.append(network_up.is_set())
        if not network_up.is_set():
            raise UnavailableError("no route to the router yet")
        sessions.append(client_session(endpoint))
        return sessions[-1]

    agent = EdgeAgent(
        settings(tmp_path),
        tmp_path / "spool",
        None,
        signer,
        ReplaySource([drive]),
        connect=connect,
        retry=FAST_RETRY,
    )
    with running(agent):
        recorder = agent.recorder
        assert recorder is not None
        wait_until(lambda: recorder.segments >= 6, message="the drive recorded offline")
        assert agent.uploader is None
        assert not agent.online.is_set()
        assert len(attempts) >= 2  # it kept trying, backing off
        assert all(s.state == "recorded" for s in agent.spool.entries())
        network_up.set()
        wait_until(agent.online.is_set, message="online")
        uploader = agent.uploader
        assert uploader is not None
        wait_until(lambda: not uploader.queue(), message="every segment uploaded")
    assert len(ingest.objects) == recorder.segments
    assert all(s.state == "committed" for s in agent.spool.entries())
    assert attempts[-1] is True
    assert len(sessions) == 1
    assert sessions[0].is_closed()  # the agent opened it, so the agent closed it


def test_an_agent_stopped_while_offline_stops_cleanly(tmp_path: Path, signer: Signer) -> None:
    attempts: list[int] = []

    def connect() -> zenoh.Session:
        attempts.append(1)
        raise UnavailableError("no router")

    agent = EdgeAgent(
        settings(tmp_path), tmp_path / "spool", None, signer, connect=connect, retry=FAST_RETRY
    )
    with running(agent):  # joins the agent's thread: the stop ends the connector's backoff
        wait_until(lambda: len(attempts) >= 3, message="a few connection attempts")
    assert agent.uploader is None
    assert agent.telemetry is None
