"""The vehicle labels its own spooled logs: a real simulated drive in a real spool.

The drive is the supervision tests' (2.5 s of the indoor drone, simulated once per session);
one spool is labelled once per module and copied where a test changes it.
"""

from __future__ import annotations

import os
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from edge_agent.deleter import Deleter
from edge_agent.labelling import (
    SpoolLabeller,
    labelled_logs,
    labelling_counts,
    read_label_state,
)
from edge_agent.settings import EdgeLabellingSettings
from edge_agent.spool import Spool
from edge_agent.status import status_lines, vehicle_status
from labeler.worker import default_labeler
from shared.ids import sha256_file
from shared.labels import read_shard
from shared.logs import read_log
from supervision import SupervisionConfig, shard_quality
from tests.labeler.logs import rewritten_log
from tests.supervision.drives import Drive, shared_drive

VEHICLE = "sim-drone-000"
FAST = SupervisionConfig(flow_preset="fast")
SETTINGS = EdgeLabellingSettings(supervision=FAST)


@dataclass(frozen=True)
class Labelled:
    """A spool holding the drive as one log, labelled by the edge."""

    root: Path
    log: str
    drive: Drive


def _spool(root: Path) -> Spool:
    return Spool(root, VEHICLE, 1 << 20)


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Drive:
    return shared_drive(tmp_path_factory, worker_id)


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory, drive: Drive) -> Labelled:
    root = tmp_path_factory.mktemp("labelled") / "spool"
    spool = _spool(root)
    log = spool.add_file(drive.mcap).log
    result = SpoolLabeller(spool, SETTINGS).step()
    assert (result.outcome, result.log) == ("labelled", log), result.detail
    return Labelled(root, log, drive)


def _copy(labelled: Labelled, tmp_path: Path) -> Spool:
    root = tmp_path / "spool"
    shutil.copytree(labelled.root, root)
    return _spool(root)


def test_a_closed_log_gets_the_shard_the_labeler_worker_makes_of_it(labelled: Labelled) -> None:
    spool = _spool(labelled.root)
    [item] = labelled_logs(labelled.root)
    assert (item.log, item.shard) == (labelled.log, spool.label_shard_path(labelled.log))
    edge = read_shard(item.shard)
    worker = default_labeler(FAST)(spool.mcap_path(labelled.log), VEHICLE, labelled.log)
    assert edge.header() == worker.header()
    assert edge.arrays.keys() == worker.arrays.keys()
    for key, array in worker.arrays.items():
        np.testing.assert_array_equal(edge.arrays[key], array, err_msg=key)
    assert item.n_pairs == len(worker) > 10
    assert (item.shard_sha256, item.shard_bytes) == (
        sha256_file(item.shard),
        item.shard.stat().st_size,
    )
    assert item.quality == shard_quality(worker)
    assert item.config_hash == FAST.config_hash()


def test_a_labelled_log_is_not_labelled_again_until_its_settings_change(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _copy(labelled, tmp_path)
    assert SpoolLabeller(spool, SETTINGS).step().outcome == "idle"
    other = EdgeLabellingSettings(supervision=FAST.model_copy(update={"doppler_k": 5.0}))
    relabeller = SpoolLabeller(spool, other)
    assert relabeller.next_log() is not None
    assert relabeller.next_log().log.log == labelled.log  # type: ignore[union-attr]


def test_the_quota_counts_the_shards_and_the_deleter_takes_them_with_their_log(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _copy(labelled, tmp_path)
    log = labelled.log
    shard, record = spool.label_shard_path(log), spool.label_state_path(log)
    files = [spool.mcap_path(log), spool.state_path(log), shard, record]
    assert spool.usage_bytes() == sum(p.stat().st_size for p in files)
    # over quota, but the log is not on the server: neither it nor its shard may go
    deleter = Deleter(spool, quota_bytes=1)
    assert deleter.step().outcome == "full"
    assert shard.is_file()
    assert record.is_file()
    assert labelled_logs(spool)
    spool.update(log, state="committed")
    result = deleter.step()
    assert (result.outcome, result.log) == ("evicted", log)
    assert not any(p.exists() for p in files)
    assert labelled_logs(spool) == []
    assert spool.usage_bytes() == 0


def test_the_deleter_frees_every_byte_of_the_log_and_its_labels(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _copy(labelled, tmp_path)
    log = labelled.log
    spool.update(log, state="committed")
    before = spool.usage_bytes()
    result = Deleter(spool, quota_bytes=1).step()
    assert result.freed == before
    assert spool.usage_bytes() == 0


def test_labels_left_without_their_log_are_dropped_before_any_log_is_evicted(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _copy(labelled, tmp_path)
    log = labelled.log
    labels = [spool.label_shard_path(log), spool.label_state_path(log)]
    orphaned = sum(p.stat().st_size for p in labels)
    spool.mcap_path(log).unlink()  # what a crash between the eviction's unlinks leaves
    spool.state_path(log).unlink()
    kept = spool.add_file(labelled.drive.mcap).log
    spool.update(kept, state="committed")
    deleter = Deleter(spool, quota_bytes=1)
    result = deleter.step()
    assert (result.outcome, result.log, result.freed) == ("evicted", None, orphaned)
    assert not any(p.exists() for p in labels)
    assert spool.mcap_path(kept).exists()
    assert deleter.step().log == kept  # then the committed log


def test_nothing_is_labelled_while_a_segment_is_recording(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _spool(tmp_path / "spool")
    log = spool.add_file(labelled.drive.mcap).log
    part = spool.part_path(spool.new_log_id())
    part.write_bytes(b"a segment being written")  # the recorder's open segment
    assert SpoolLabeller(spool, SETTINGS).step().outcome == "recording"
    assert read_label_state(spool.label_state_path(log)) is None
    counts = labelling_counts(spool)
    assert (counts.pending, counts.labelled) == (1, 0)
    allowed = SETTINGS.model_copy(update={"while_recording": True})
    assert SpoolLabeller(spool, allowed).step().outcome == "labelled"


def test_recording_that_starts_mid_log_puts_it_back_without_counting_an_attempt(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _spool(tmp_path / "spool")
    log = spool.add_file(labelled.drive.mcap).log
    calls: list[int] = []

    def recording() -> bool:
        calls.append(1)
        return len(calls) >= 2  # idle when the step starts, recording at the first stage

    result = SpoolLabeller(spool, SETTINGS, recording=recording).step()
    assert (result.outcome, result.log) == ("recording", log)
    assert "before odometry" in result.detail
    record = read_label_state(spool.label_state_path(log))
    assert record is not None
    assert (record.status, record.attempts) == ("pending", 0)
    assert not spool.label_shard_path(log).exists()


def test_a_stop_between_stages_leaves_the_log_pending_and_the_next_run_labels_it(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _spool(tmp_path / "spool")
    log = spool.add_file(labelled.drive.mcap).log
    stop = threading.Event()
    calls: list[int] = []

    def recording() -> bool:
        calls.append(1)
        if len(calls) == 2:  # checked before the odometry: the daemon is told to stop now
            stop.set()
        return False

    result = SpoolLabeller(spool, SETTINGS, recording=recording, stop=stop).step()
    assert (result.outcome, result.log, result.detail) == (
        "stopped",
        log,
        "stopped before supervision",
    )
    assert SpoolLabeller(spool, SETTINGS, stop=stop).step().outcome == "stopped"
    record = read_label_state(spool.label_state_path(log))
    assert record is not None
    assert (record.status, record.attempts) == ("pending", 0)
    done = SpoolLabeller(spool, SETTINGS).step()
    assert (done.outcome, done.log) == ("labelled", log)
    record = read_label_state(spool.label_state_path(log))
    assert record is not None
    assert (record.status, record.attempts) == ("labelled", 1)


def test_a_log_evicted_while_it_is_labelled_leaves_no_shard_behind(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _spool(tmp_path / "spool")
    log = spool.add_file(labelled.drive.mcap).log
    calls: list[int] = []

    def recording() -> bool:
        calls.append(1)
        if len(calls) == 3:  # checked before the extraction: the deleter takes the log now
            spool.remove(log)
        return False

    result = SpoolLabeller(spool, SETTINGS, recording=recording).step()
    assert (result.outcome, result.log) == ("idle", log)
    assert result.detail == "the log left the spool meanwhile"
    assert not spool.label_shard_path(log).exists()
    assert not spool.label_state_path(log).exists()
    assert spool.usage_bytes() == 0


def test_a_log_that_cannot_be_labelled_fails_once_with_its_reason(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _spool(tmp_path / "spool")
    no_radar = rewritten_log(read_log(labelled.drive.mcap), tmp_path / "e.mcap", radar=[])
    log = spool.add_file(no_radar).log
    labeller = SpoolLabeller(spool, SETTINGS)
    result = labeller.step()
    assert (result.outcome, result.log) == ("rejected", log)
    assert "NoRadarError" in result.detail
    assert labeller.step().outcome == "idle"  # not tried again
    counts = labelling_counts(spool)
    assert (counts.failed, counts.pending, counts.labelled) == (1, 0, 0)
    assert "radar frames" in counts.failures[log]
    assert not spool.label_shard_path(log).exists()


def test_the_status_shows_labelling_progress(labelled: Labelled, tmp_path: Path) -> None:
    spool = _copy(labelled, tmp_path)
    no_radar = rewritten_log(read_log(labelled.drive.mcap), tmp_path / "e.mcap", radar=[])
    failed = spool.add_file(no_radar).log
    assert SpoolLabeller(spool, SETTINGS).step().outcome == "rejected"
    spool.add_file(labelled.drive.mcap)
    status = vehicle_status(spool.root, VEHICLE)
    got = status.labelling
    assert (got.labelled, got.pending, got.failed) == (1, 1, 1)
    assert got.pairs == labelled_logs(spool)[0].n_pairs
    assert failed in got.failures
    again = type(status).from_json(status.to_json())
    assert again.labelling == got
    assert any(
        line.startswith("labelling: 1 labelled, 1 pending, 1 failed")
        for line in status_lines(status)
    )


def test_the_labelling_thread_is_niced_and_the_others_are_not(
    labelled: Labelled, tmp_path: Path
) -> None:
    spool = _copy(labelled, tmp_path)
    labeller = SpoolLabeller(spool, SETTINGS.model_copy(update={"nice": 3}))
    seen: dict[str, int] = {}

    def work() -> None:
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        labeller.lower_priority()
        labeller.step()
        labeller.lower_priority()
        seen["delta"] = os.getpriority(os.PRIO_PROCESS, tid) - before

    main = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert seen["delta"] == 3  # once per thread, not once per step
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == main
