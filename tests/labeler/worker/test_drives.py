"""A drive's segments labelled with the state carried across the cut (issue 16).

The shared 2.5 s drone drive (moving from its first frame) is cut by the edge's own recorder
into a 1.5 s segment and a 0.9 s one. Alone, the second cannot start (no standstill, and 0.9 s
is too short a window to align vision with the IMU); from the first one's end state it does.
Real parts throughout: the recorder, a SQLite catalog, a file store, the odometry and the
supervision extraction.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edge_agent.recorder import Recorder
from edge_agent.sources import ReplaySource
from edge_agent.spool import Spool
from ingest.validation import scan_log
from labeler.worker import LabelWorker, Status, default_labeler
from labeler.worker.drives import (
    DriveStates,
    SegmentEndState,
    abuts,
    end_state_key,
)
from labeler.worker.errors import EndStateError
from odometry.vio import InitializationError
from shared.catalog import Catalog, JobState, LogRecord, LogState, open_catalog
from shared.config import CatalogSettings
from shared.labels import read_shard, write_shard
from shared.logs import TopicNames
from shared.store import FileStore, label_key, log_key
from supervision import SupervisionConfig
from supervision.config import LABELER_VERSION
from supervision.drive import DriveLabels, label_segment
from tests.supervision.drives import Drive

VEHICLE = "sim-drone-000"


def _fields(record: logging.LogRecord) -> dict[str, Any]:
    """The structured fields of an ``event`` log record."""
    fields: dict[str, Any] = record.__dict__["fields"]
    return fields


VERSION = LABELER_VERSION
FAST = SupervisionConfig(flow_preset="fast")


@pytest.fixture(scope="module")
def segments(drive: Drive, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The drive cut by the edge's recorder at 1.5 s (its own stamps kept)."""
    spool = Spool(tmp_path_factory.mktemp("spool"), VEHICLE, chunk_size=1 << 20)
    recorder = Recorder(spool, ReplaySource([drive.mcap], retime=False), segment_s=1.5)
    while recorder.step().outcome != "end":
        pass
    paths = [spool.mcap_path(e.log) for e in spool.entries()]
    assert len(paths) == 2
    return paths


@pytest.fixture(scope="module")
def first_labels(segments: list[Path]) -> DriveLabels:
    """The first segment labelled alone (it starts on its own: a moving start)."""
    return label_segment(segments[0], FAST, log_id="a", vehicle_id=VEHICLE)


@pytest.fixture
def catalog(tmp_path: Path) -> Iterator[Catalog]:
    cat = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}"))
    cat.add_vehicle(VEHICLE, "11" * 32)
    yield cat
    cat.close()


@pytest.fixture
def store(tmp_path: Path) -> FileStore:
    return FileStore(tmp_path / "store")


def _register(catalog: Catalog, store: FileStore, path: Path) -> str:
    """Store and register a segment as ingest does (span from the validation scan), queue it."""
    log = path.stem
    key = log_key(VEHICLE, log)
    info = store.put_file(key, path)
    facts = scan_log(path, TopicNames())
    record = LogRecord(
        VEHICLE, log, key, info.sha256, info.size, facts.duration_s, facts.start_ns, facts.end_ns
    )
    catalog.register_log(record)
    catalog.enqueue_job(VEHICLE, log, max_attempts=1)
    return log


def _worker(catalog: Catalog, store: FileStore) -> LabelWorker:
    """A worker with the default labeler that carries state (``visc label --worker``'s)."""
    labeler = default_labeler(FAST, drives=DriveStates(catalog, store, VERSION))
    return LabelWorker(catalog, store, "worker-drives", labeler=labeler, lease_s=60.0)


def test_the_second_segment_alone_cannot_start(segments: list[Path]) -> None:
    with pytest.raises(InitializationError, match="could not initialise"):
        label_segment(segments[1], FAST)


def test_consecutive_segments_carry_the_state_and_the_second_starts_at_the_prior(
    catalog: Catalog,
    store: FileStore,
    segments: list[Path],
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
) -> None:
    first, second = (_register(catalog, store, p) for p in segments)
    worker = _worker(catalog, store)
    with caplog.at_level(logging.INFO, logger="visc.labeler.worker"):
        one = worker.step()
        two = worker.step()
    assert one.status == Status.DONE, one.error
    assert two.status == Status.DONE, two.error
    assert (one.log_id, two.log_id) == (first, second)
    reasons = [_fields(r)["reason"] for r in caplog.records if r.getMessage() == "label_prior"]
    assert reasons == ["first_segment", "carried"]
    assert [j.state for j in catalog.list_jobs()] == [JobState.DONE, JobState.DONE]

    # each end state lies beside its shard; the second says it started from the first's
    ends = [
        SegmentEndState.from_json(store.get_bytes(end_state_key(VERSION, VEHICLE, log)), log)
        for log in (first, second)
    ]
    assert [e.prior_used for e in ends] == [False, True]
    assert ends[1].start_ns - ends[0].end_ns < 50_000_000  # abutting segments
    assert ends[0].start_ns <= ends[0].state.t_ns <= ends[0].end_ns

    # the second segment's labels start at its first radar frames, not seconds in
    store.get_file(label_key(VERSION, VEHICLE, second), tmp_path / "two.npz")
    shard = read_shard(tmp_path / "two.npz")
    assert len(shard) >= 5
    start = catalog.get_log(VEHICLE, second)
    assert start is not None
    assert (shard.arrays["pair_t1_ns"][0] - start.start_ns) / 1e9 < 0.25
    # the carried motion is the drone's: the labelled relative motions are finite and move
    steps = np.linalg.norm(shard.arrays["pair_T_21"][:, :3, 3], axis=1)
    assert np.isfinite(steps).all()
    assert steps.mean() > 1e-3


def test_a_mismatched_predecessor_falls_back_to_the_segments_own_start(
    catalog: Catalog,
    store: FileStore,
    segments: list[Path],
    caplog: pytest.LogCaptureFixture,
) -> None:
    first, second = (_register(catalog, store, p) for p in segments)
    worker = _worker(catalog, store)
    assert worker.step().status == Status.DONE
    key = end_state_key(VERSION, VEHICLE, first)
    good = SegmentEndState.from_json(store.get_bytes(key), key)
    # the stored end state now names another span than the catalog's log: not its state
    wrong = dataclasses.replace(good, end_ns=good.end_ns - 400_000_000)
    store.delete(key)
    store.put_bytes(key, wrong.to_json())
    caplog.clear()  # only the second step's records (the first's reach caplog where an earlier
    # test in this process left the logger at INFO)
    with caplog.at_level(logging.INFO, logger="visc.labeler.worker"):
        outcome = worker.step()
    lookups = [r for r in caplog.records if r.getMessage() == "label_prior"]
    assert [_fields(r)["reason"] for r in lookups] == ["mismatch"]
    assert lookups[0].levelno == logging.WARNING
    assert "span" in _fields(lookups[0])["detail"]
    # today's initialisation ran and (0.9 s, moving) could not start, as without carrying:
    # no labels and no end state (the job fails, or ends too short where the worker says so)
    assert outcome.status in (Status.FAILED, Status.DONE)
    assert outcome.key is None
    assert not store.exists(label_key(VERSION, VEHICLE, second))
    assert not store.exists(end_state_key(VERSION, VEHICLE, second))


def test_a_prior_that_does_not_abut_leaves_the_labels_byte_identical(
    segments: list[Path], first_labels: DriveLabels, tmp_path: Path
) -> None:
    fresh = first_labels
    assert fresh.end_state is not None
    assert not fresh.prior_used
    # the second segment's end state is after the first segment starts: no carried start
    later = label_segment(segments[1], FAST, prior=fresh.end_state)
    assert later.prior_used
    assert later.end_state is not None
    again = label_segment(segments[0], FAST, log_id="a", vehicle_id=VEHICLE, prior=later.end_state)
    assert not again.prior_used
    a = write_shard(tmp_path / "fresh.npz", fresh.shard).read_bytes()
    b = write_shard(tmp_path / "again.npz", again.shard).read_bytes()
    assert a == b


def test_abutting_needs_one_vehicle_stored_logs_and_a_short_cut() -> None:
    base = LogRecord(VEHICLE, "a", "k", "0" * 64, 1, 30.0, 1_000, 30_000_001_000)
    nxt = dataclasses.replace(base, log_id="b", start_ns=30_000_006_000, end_ns=60_000_000_000)
    assert abuts(base, nxt)
    assert not abuts(nxt, base)  # it starts long before the other ends
    assert not abuts(base, dataclasses.replace(nxt, vehicle_id="other"))
    assert not abuts(base, dataclasses.replace(nxt, start_ns=base.end_ns + 600_000_000))
    assert not abuts(dataclasses.replace(base, state=LogState.QUARANTINED), nxt)
    assert not abuts(base, dataclasses.replace(nxt, start_ns=0, end_ns=0))  # no span known
    latched = dataclasses.replace(nxt, start_ns=base.end_ns - 1)  # the recorder's latched tf
    assert abuts(base, latched)


def test_an_end_state_of_another_schema_is_refused(first_labels: DriveLabels) -> None:
    labels = first_labels
    assert labels.end_state is not None
    state = SegmentEndState(VEHICLE, "a", VERSION, 1, 2, False, labels.end_state)
    back = SegmentEndState.from_json(state.to_json(), "x")
    assert back.state.t_ns == labels.end_state.t_ns
    np.testing.assert_array_equal(back.state.T_world_body, labels.end_state.T_world_body)
    doc = json.loads(state.to_json())
    doc["schema_version"] = 2
    with pytest.raises(EndStateError, match="schema 2"):
        SegmentEndState.from_json(json.dumps(doc).encode(), "x")
    doc["schema_version"] = 1
    doc["state"]["sigmas"]["velocity_ms"] = 0.0
    with pytest.raises(EndStateError, match="sigmas must be positive"):
        SegmentEndState.from_json(json.dumps(doc).encode(), "x")
