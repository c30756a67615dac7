"""A labelling process killed mid-log: the next run labels that log again from the start.

A real subprocess labels a real spool (the supervision tests' simulated drive) and is killed
with SIGKILL once its ``labelling`` record is on disk, i.e. while the odometry runs.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edge_agent.labelling import SpoolLabeller, labelled_logs, read_label_state
from edge_agent.settings import EdgeLabellingSettings
from edge_agent.spool import Spool
from shared.labels import read_shard
from supervision import SupervisionConfig
from tests.supervision.drives import Drive, shared_drive

VEHICLE = "sim-drone-000"
SETTINGS = EdgeLabellingSettings(supervision=SupervisionConfig(flow_preset="fast"))
REPO = Path(__file__).resolve().parents[2]

CHILD = """
import sys
from pathlib import Path
from edge_agent.labelling import SpoolLabeller
from edge_agent.settings import EdgeLabellingSettings
from edge_agent.spool import Spool
settings = EdgeLabellingSettings.model_validate_json(sys.argv[2])
SpoolLabeller(Spool(Path(sys.argv[1]), "sim-drone-000", 1 << 20), settings).step()
"""


@pytest.fixture(scope="module")
def crashed(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> tuple[Path, str]:
    """A spool whose labelling process was killed mid-log, and that log's id."""
    drive: Drive = shared_drive(tmp_path_factory, worker_id)
    root = tmp_path_factory.mktemp("crashed") / "spool"
    log = Spool(root, VEHICLE, 1 << 20).add_file(drive.mcap).log
    record = root / "labels" / f"{log}.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(root), SETTINGS.model_dump_json()], cwd=REPO, env=env
    )
    try:
        deadline = time.monotonic() + 120
        while not record.exists():
            assert child.poll() is None, "the labelling process ended before it started a log"
            assert time.monotonic() < deadline, "no labelling record within 120 s"
            time.sleep(0.01)
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait()
    assert json.loads(record.read_text())["status"] == "labelling"
    return root, log


def test_a_kill_mid_log_leaves_its_labelling_record_and_no_shard(
    crashed: tuple[Path, str],
) -> None:
    root, log = crashed
    spool = Spool(root, VEHICLE, 1 << 20, create=False)
    record = read_label_state(spool.label_state_path(log))
    assert record is not None
    assert (record.status, record.attempts) == ("labelling", 1)
    assert not spool.label_shard_path(log).exists()
    assert labelled_logs(root) == []


def test_the_next_run_labels_the_crashed_log_again_from_the_start(
    crashed: tuple[Path, str], tmp_path: Path
) -> None:
    root = tmp_path / "spool"
    shutil.copytree(crashed[0], root)
    spool = Spool(root, VEHICLE, 1 << 20)
    result = SpoolLabeller(spool, SETTINGS).step()
    assert (result.outcome, result.log) == ("labelled", crashed[1])
    record = read_label_state(spool.label_state_path(crashed[1]))
    assert record is not None
    assert (record.status, record.attempts) == ("labelled", 2)
    [item] = labelled_logs(spool)
    assert len(read_shard(item.shard)) == item.n_pairs == result.n_pairs > 10


def test_a_log_that_crashed_max_attempts_times_is_failed_not_retried(
    crashed: tuple[Path, str], tmp_path: Path
) -> None:
    root = tmp_path / "spool"
    shutil.copytree(crashed[0], root)
    spool = Spool(root, VEHICLE, 1 << 20)
    labeller = SpoolLabeller(spool, SETTINGS.model_copy(update={"max_attempts": 1}))
    result = labeller.step()
    assert (result.outcome, result.log) == ("rejected", crashed[1])
    assert "crashed 1 times" in result.detail
    assert labeller.step().outcome == "idle"
    record = read_label_state(spool.label_state_path(crashed[1]))
    assert record is not None
    assert record.status == "failed"
