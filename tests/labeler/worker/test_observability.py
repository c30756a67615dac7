"""The worker's metrics, claim events, endpoint and idle back-off, with a real catalog and store."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from labeler.settings import LabelerSettings, WorkerSection
from labeler.worker import (
    Labeler,
    LabelerMetrics,
    LabelWorker,
    Status,
    idle_backoff,
    run_worker,
)
from shared.catalog import Catalog, open_catalog
from shared.config import CatalogSettings, ConfigError, load_settings
from shared.health import HealthServer, catalog_check, store_check
from shared.labels import LabelShard
from shared.store import FileStore
from supervision import SupervisionConfig, label_log
from supervision.config import LABELER_VERSION
from tests.labeler.worker.jobs import queue_log
from tests.servers.health import get, served_port
from tests.servers.visc import Process, visc
from tests.supervision.drives import Drive

KEY_HEX = "22" * 32
VEHICLE = "sim-drone-000"


class Clock:
    """A settable clock for the metrics (the catalog keeps real time)."""

    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def catalog(tmp_path: Path) -> Iterator[Catalog]:
    cat = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}"))
    cat.add_vehicle(VEHICLE, KEY_HEX)
    yield cat
    cat.close()


def _add_log(catalog: Catalog, store: FileStore, log: str, path: Path) -> None:
    queue_log(catalog, store, VEHICLE, log, path, max_attempts=2)


def _labeler(drive: Drive) -> Labeler:
    config = SupervisionConfig(flow_preset="fast")

    def label(path: Path, vehicle: str, log: str) -> LabelShard:
        return label_log(path, drive.trajectory(), config, log_id=log, vehicle_id=vehicle)

    return label


def test_a_real_job_and_a_bad_log_show_in_the_metrics_events_and_endpoint(
    catalog: Catalog,
    tmp_path: Path,
    drive: Drive,
    caplog: pytest.LogCaptureFixture,
) -> None:
    store = FileStore(tmp_path / "store")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file" * 20)
    _add_log(catalog, store, "bad-log", bad)
    _add_log(catalog, store, "good-log", drive.mcap)
    metrics = LabelerMetrics()
    metrics.watch(catalog, refresh_s=0.0)  # every scrape reads the catalog
    assert metrics.value("visc_labeler_queue_jobs", state="queued") == 2
    worker = LabelWorker(
        catalog, store, "w-obs", labeler=_labeler(drive), lease_s=30.0, metrics=metrics
    )
    with caplog.at_level(logging.INFO, logger="visc.labeler.worker"):
        counts = run_worker(worker, threading.Event(), until_empty=True)
    assert counts == {"done": 1, "failed": 1, "idle": 1, "lost": 0}

    claims = [r for r in caplog.records if getattr(r, "event", "") == "job_claimed"]
    assert [c.fields["log_id"] for c in claims] == ["bad-log", "good-log"]  # type: ignore[attr-defined]
    first = claims[0].fields  # type: ignore[attr-defined]
    assert (first["attempt"], first["max_attempts"]) == (1, 2)
    assert (first["labeler_version"], first["worker_id"], first["vehicle_id"]) == (
        LABELER_VERSION, "w-obs", VEHICLE,
    )  # fmt: skip
    assert isinstance(first["job_id"], int)

    assert metrics.value("visc_labeler_jobs_total", result="done") == 1
    assert metrics.value("visc_labeler_jobs_total", result="failed") == 1
    assert metrics.value("visc_labeler_failures_total", reason="LogError") == 1  # bad magic
    assert metrics.value("visc_labeler_claims_total") == 2
    assert metrics.value("visc_labeler_idle_polls_total") == 1
    assert metrics.value("visc_labeler_job_seconds_count") == 2
    assert metrics.value("visc_labeler_current_job_seconds") == 0
    assert metrics.value("visc_labeler_queue_jobs", state="failed") == 1
    assert metrics.value("visc_labeler_queue_jobs", state="running") == 0
    assert metrics.value("visc_labeler_queue_jobs", state="queued") == 0
    assert metrics.value("visc_labeler_expired_leases") == 0

    checks = {"catalog": catalog_check(catalog), "store": store_check(store)}
    with HealthServer(metrics.registry, checks) as endpoint:
        port = endpoint.serve(0)
        text = get(port, "/metrics")[2]
        ready = json.loads(get(port, "/readyz")[2])
    assert 'visc_labeler_jobs_total{result="done"} 1.0' in text
    assert 'visc_labeler_queue_jobs{state="failed"} 1.0' in text
    assert 'visc_labeler_queue_jobs{state="done"}' not in text  # history: visc status has it
    assert ready == {"ready": True, "checks": ["catalog", "store"]}


def test_the_failure_reason_is_the_exception_class(catalog: Catalog, tmp_path: Path) -> None:
    store = FileStore(tmp_path / "store")
    log = tmp_path / "any.mcap"
    log.write_bytes(b"bytes")
    _add_log(catalog, store, "log-x", log)

    def refuse(path: Path, vehicle: str, log_id: str) -> LabelShard:
        raise OSError(f"disk full while labelling {path}")

    metrics = LabelerMetrics()
    worker = LabelWorker(catalog, store, "w-fail", labeler=refuse, metrics=metrics)
    assert worker.step().status == Status.FAILED
    assert metrics.value("visc_labeler_failures_total", reason="OSError") == 1
    assert metrics.value("visc_labeler_jobs_total", result="failed") == 1


def test_lease_gauges_report_a_dead_workers_lease(catalog: Catalog, tmp_path: Path) -> None:
    store = FileStore(tmp_path / "store")
    log = tmp_path / "any.mcap"
    log.write_bytes(b"bytes")
    _add_log(catalog, store, "log-y", log)
    job = catalog.claim_job("dead-worker", lease_s=60.0)
    assert job is not None
    clock = Clock(job.updated_at + 100.0)
    metrics = LabelerMetrics(clock=clock)
    metrics.watch(catalog, refresh_s=30.0)
    assert metrics.value("visc_labeler_queue_jobs", state="running") == 1
    assert metrics.value("visc_labeler_oldest_lease_age_seconds") == pytest.approx(100.0)
    assert metrics.value("visc_labeler_expired_leases") == 1
    catalog.fail_job(job.job_id, "dead-worker", "gone", retry=False)
    clock.now += 10.0  # within refresh_s: the cached figures, no new query
    assert metrics.value("visc_labeler_queue_jobs", state="running") == 1
    clock.now += 30.0
    assert metrics.value("visc_labeler_queue_jobs", state="running") == 0
    assert metrics.value("visc_labeler_expired_leases") == 0


def test_the_current_job_ages_while_it_is_in_hand() -> None:
    clock = Clock(1000.0)
    metrics = LabelerMetrics(clock=clock)
    metrics.claimed()
    clock.now += 42.0
    assert metrics.value("visc_labeler_current_job_seconds") == pytest.approx(42.0)
    metrics.finished("done")
    assert metrics.value("visc_labeler_current_job_seconds") == 0
    assert metrics.value("visc_labeler_job_seconds_sum") == pytest.approx(42.0)


def test_queue_gauges_vanish_and_errors_count_when_the_catalog_is_closed(tmp_path: Path) -> None:
    catalog = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'c.sqlite'}"))
    metrics = LabelerMetrics()
    metrics.watch(catalog, refresh_s=0.0)
    assert metrics.value("visc_labeler_queue_jobs", state="queued") == 0
    catalog.close()
    text = "".join(s.name for m in metrics.registry.collect() for s in m.samples)
    assert "visc_labeler_queue_jobs" not in text
    assert metrics.value("visc_labeler_catalog_errors_total") >= 1


def test_the_idle_schedule_doubles_from_the_first_wait_to_the_cap_and_resets() -> None:
    defaults = WorkerSection()
    backoff = idle_backoff(defaults.idle_initial_s, defaults.idle_max_s)
    assert [backoff.next_delay() for _ in range(7)] == [1.0, 2.0, 4.0, 8.0, 15.0, 15.0, 15.0]
    backoff.reset()
    assert backoff.next_delay() == 1.0


def test_the_back_off_is_set_from_the_file_and_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = tmp_path / "visc.toml"
    config.write_text("[labeler.worker]\nidle_initial_s = 0.5\nidle_max_s = 3\n")
    section = load_settings(LabelerSettings, config).labeler.worker
    backoff = idle_backoff(section.idle_initial_s, section.idle_max_s)
    assert [backoff.next_delay() for _ in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]
    monkeypatch.setenv("VISC_LABELER__WORKER__IDLE_MAX_S", "1.5")
    assert load_settings(LabelerSettings, config).labeler.worker.idle_max_s == 1.5
    config.write_text("[labeler.worker]\nidle_initial_s = 20\n")
    monkeypatch.delenv("VISC_LABELER__WORKER__IDLE_MAX_S")
    with pytest.raises(ConfigError, match=r"idle_max_s 15\.0 is below idle_initial_s 20\.0"):
        load_settings(LabelerSettings, config)


def test_visc_label_worker_logs_its_back_off_from_the_settings(tmp_path: Path) -> None:
    data = tmp_path / "data"
    settings = {"LABELER__WORKER__IDLE_INITIAL_S": "0.25", "LABELER__WORKER__IDLE_MAX_S": "4"}
    done = visc(data, "label", "--worker", "--until-empty", "--json", **settings)
    assert done.returncode == 0, done.stderr
    assert "label_worker_start" in done.stderr
    assert "idle_initial_s=0.25 idle_max_s=4" in done.stderr
    assert json.loads(done.stdout)["idle"] == 1


def test_visc_label_worker_serves_its_endpoint_until_stopped(tmp_path: Path) -> None:
    worker = Process(
        "label-worker", tmp_path / "data", ["label", "--worker", "--metrics-port", "0"]
    )
    try:
        worker.start("label_worker_start")
        port = served_port(worker.output())
        assert get(port, "/healthz")[0] == 200
        status, _, body = get(port, "/readyz")
        assert (status, json.loads(body)) == (200, {"ready": True, "checks": ["catalog", "store"]})
        status, _, text = get(port, "/metrics")
        assert status == 200
        assert 'visc_labeler_queue_jobs{state="queued"} 0.0' in text
        assert "visc_labeler_idle_polls_total" in text
        assert get(port, "/jobs")[0] == 404
        assert worker.terminate() == 0
        assert "label_worker_stop" in worker.output()
    finally:
        worker.kill()


def test_visc_label_worker_refuses_a_bad_port_and_an_address_it_cannot_bind(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    done = visc(data, "label", "--worker", "--metrics-port", "70000")
    assert done.returncode == 2, done.stderr
    assert "--metrics-port: a port is 0 to 65535, not 70000" in done.stderr
    done = visc(data, "label", "--worker", "--metrics-port", "0", "--metrics-host", "192.0.2.1")
    assert done.returncode == 5, done.stderr
    assert "cannot serve health and metrics on 192.0.2.1:0" in done.stderr
