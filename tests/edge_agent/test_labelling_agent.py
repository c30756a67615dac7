"""The labelling daemon in the edge agent, and ``visc edge label``, on a real simulated drive."""

from __future__ import annotations

import json
import shutil
import threading
from pathlib import Path

import pytest
import zenoh

from edge_agent.agent import EdgeAgent
from edge_agent.labelling import labelled_logs
from edge_agent.settings import EdgeSettings
from edge_agent.spool import Spool
from shared.errors import UnavailableError
from shared.protocol import Signer
from shared.retry import RetryPolicy
from tests.edge_agent.conftest import CHUNK, VEHICLE
from tests.supervision.drives import Drive, shared_drive
from tests.waiting import wait_until
from visc.cli import main

FAST = {"flow_preset": "fast"}


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Drive:
    return shared_drive(tmp_path_factory, worker_id)


def _offline() -> zenoh.Session:
    raise UnavailableError("no router in this test")


def test_the_agent_labels_its_closed_logs_offline_and_reports_the_counts(
    tmp_path: Path, signer: Signer, drive: Drive
) -> None:
    root = tmp_path / "spool"
    log = Spool(root, VEHICLE, CHUNK).add_file(drive.mcap).log
    settings = EdgeSettings.model_validate(
        {"vehicle": VEHICLE, "chunk_size": CHUNK,
         "labelling": {"enabled": True, "poll_s": 0.1, "supervision": FAST}}
    )  # fmt: skip
    agent = EdgeAgent(
        settings,
        root,
        None,
        signer,
        connect=_offline,
        retry=RetryPolicy(initial_s=0.05, max_delay_s=0.2),
    )
    assert [d.name for d in agent.offline_daemons()] == ["deleter", "labelling"]
    thread = threading.Thread(target=agent.run)
    thread.start()
    try:
        wait_until(lambda: bool(labelled_logs(root)), timeout_s=120, message="the log labelled")
        report = agent.report()
    finally:
        agent.stop.set()
        thread.join(60)
    assert not thread.is_alive()
    [item] = labelled_logs(root)
    assert item.log == log
    assert item.n_pairs > 10
    assert report["labelling"]["labelled"] == 1
    assert report["labelling"]["pairs"] == item.n_pairs


def test_an_agent_without_labelling_enabled_has_no_labelling_daemon(
    tmp_path: Path, signer: Signer
) -> None:
    settings = EdgeSettings.model_validate({"vehicle": VEHICLE, "chunk_size": CHUNK})
    agent = EdgeAgent(settings, tmp_path / "spool", None, signer, connect=_offline)
    assert "labelling" not in [d.name for d in agent.offline_daemons()]
    assert "labelling" not in agent.report()


def _label(tmp_path: Path, root: Path, *args: str) -> int:
    base = ["--data-dir", str(tmp_path / "data"), "edge", "label", "--spool", str(root)]
    return main([*base, "--vehicle", VEHICLE, *args])


def test_visc_edge_label_labels_every_log_and_prints_the_counts(
    tmp_path: Path, drive: Drive, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "spool"
    log = Spool(root, VEHICLE, CHUNK).add_file(drive.mcap).log
    assert _label(tmp_path, root, "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    assert [(r["log"], r["outcome"]) for r in doc["results"]] == [(log, "labelled"), (None, "idle")]
    assert (doc["counts"]["labelled"], doc["counts"]["pending"]) == (1, 0)
    assert _label(tmp_path, root) == 0  # nothing left
    assert capsys.readouterr().out.splitlines() == [
        "idle: nothing to label",
        f"labelling: 1 labelled, 0 pending, 0 failed; {doc['counts']['pairs']} pairs, "
        f"{doc['counts']['shard_bytes']} bytes of shards",
    ]


def test_visc_edge_label_refuses_while_a_segment_is_recorded(
    tmp_path: Path, drive: Drive, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "spool"
    spool = Spool(root, VEHICLE, CHUNK)
    shutil.copyfile(drive.mcap, spool.part_path(spool.new_log_id()))  # being recorded
    spool.add_file(drive.mcap)
    assert _label(tmp_path, root) == 6
    assert capsys.readouterr().out.splitlines()[0] == "recording: a segment is being recorded"
    assert labelled_logs(root) == []
