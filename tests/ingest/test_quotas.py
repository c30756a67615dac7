"""Staging quotas: per-vehicle staged bytes and open uploads, a total bound, a disk reserve, and
the sweep of abandoned uploads while the service runs.

A refusal is ``unavailable`` and marked retryable (busy: the vehicle keeps its log and retries
later), and it never touches another vehicle's uploads.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from edge_agent.ingest_client import IngestClient
from edge_agent.spool import Spool
from edge_agent.uploader import Uploader as EdgeUploader
from ingest.errors import StagingQuotaError
from ingest.quota import QuotaLimits, StagingQuota, free_bytes_of
from ingest.service import IngestService
from ingest.settings import GiB
from ingest.staging import Staging
from shared.protocol import UploadRef
from shared.transport.errors import RemoteRefusedError, RemoteUnavailableError
from tests.ingest.client import Uploader, read_chunks, upload_ref
from tests.ingest.conftest import Fleet
from tests.waiting import wait_until

CHUNK = 64 * 1024
DATA = bytes(range(256)) * (CHUNK // 256)


def claim(i: int, log_size: int) -> UploadRef:
    """A distinct upload claiming ``log_size`` bytes; its chunk 0 is :data:`DATA`."""
    return UploadRef(hashlib.sha256(f"log {i}".encode()).hexdigest(), log_size, CHUNK)


def refusals(fleet: Fleet, bound: str) -> float:
    return fleet.service.metrics.value("visc_ingest_quota_refusals_total", bound=bound)


def staged(fleet: Fleet, vehicle: str) -> list[Path]:
    return sorted((fleet.settings.staging_dir / vehicle).glob("*/*/data"))


def flood(up: Uploader, n: int, log_size: int) -> tuple[int, int]:
    """``n`` new uploads of ``log_size`` bytes each, one chunk each: (admitted, refused)."""
    admitted, refused = 0, []
    for i in range(n):
        try:
            assert up.chunk(f"flood-{i:02d}", claim(i, log_size), 0, DATA).stored
            admitted += 1
        except RemoteUnavailableError as err:
            refused.append(err)
    for err in refused:  # busy: the vehicle keeps its log and tries again later
        assert "staging quota exceeded" in err.message
        assert "retry later" in err.message
        assert err.retryable is True
    return admitted, len(refused)


def test_20_uploads_each_claiming_4_gib_get_only_what_the_vehicle_quota_admits(
    fleet: Fleet,
) -> None:
    limits = fleet.settings.ingest
    assert (limits.max_log_bytes, limits.max_vehicle_staged_bytes) == (4 * GiB, 8 * GiB)
    free = shutil.disk_usage(fleet.settings.staging_dir).free
    assert free >= 8 * GiB + limits.staging_min_free_bytes, "the test needs 10 GiB free"
    assert flood(fleet.uploader("car-a"), 20, 4 * GiB) == (2, 18)
    assert refusals(fleet, "vehicle_bytes") == 18
    assert len(staged(fleet, "car-a")) == 2
    metrics = fleet.service.metrics
    assert metrics.value("visc_ingest_open_uploads") == 2
    assert metrics.value("visc_ingest_staged_claimed_bytes") == 8 * GiB
    assert metrics.value("visc_ingest_rejections_total", kind="chunk", reason="quota") == 18


def test_a_vehicle_under_its_quota_is_unaffected_by_another_vehicles_flood(
    fleet: Fleet, good_log: Path
) -> None:
    assert flood(fleet.uploader("car-a"), 20, 4 * GiB) == (2, 18)
    reply = fleet.uploader("car-b").upload("log-1", good_log, CHUNK)
    assert reply.state == "committed"
    assert fleet.store.get_bytes(reply.object_key) == good_log.read_bytes()
    assert len(staged(fleet, "car-a")) == 2  # the flood's admitted uploads are still open


def test_the_open_upload_bound_refuses_a_new_upload_until_one_is_committed(
    make_fleet: Callable[..., Fleet], good_log: Path
) -> None:
    fleet = make_fleet(max_uploads_per_vehicle=2)
    up = fleet.uploader("car-a")
    ref = upload_ref(good_log, CHUNK)
    first = next(read_chunks(good_log, CHUNK))[1]
    for log in ("log-1", "log-2"):
        assert up.chunk(log, ref, 0, first).stored
    with pytest.raises(RemoteUnavailableError, match="2 uploads open"):
        up.chunk("log-3", ref, 0, first)
    assert refusals(fleet, "vehicle_uploads") == 1
    assert up.chunk("log-2", ref, 1, next(c for i, c in read_chunks(good_log, CHUNK) if i == 1))
    assert fleet.uploader("car-b").chunk("log-3", ref, 0, first).stored  # another vehicle's own
    assert up.upload("log-1", good_log, CHUNK).state == "committed"
    assert up.upload("log-3", good_log, CHUNK).state == "committed"  # admitted now


def test_the_total_bound_and_the_disk_reserve_refuse_new_uploads(
    make_fleet: Callable[..., Fleet],
) -> None:
    mib = 1 << 20
    fleet = make_fleet(
        max_log_bytes=mib, max_vehicle_staged_bytes=2 * mib, max_staged_bytes=3 * mib
    )
    assert flood(fleet.uploader("car-a"), 3, mib) == (2, 1)
    assert refusals(fleet, "vehicle_bytes") == 1
    car_b = fleet.uploader("car-b")
    assert car_b.chunk("b-1", claim(100, mib), 0, DATA).stored
    with pytest.raises(RemoteUnavailableError, match="max_staged_bytes"):
        car_b.chunk("b-2", claim(101, mib), 0, DATA)
    assert refusals(fleet, "total_bytes") == 1


def test_an_upload_the_disk_cannot_hold_with_its_reserve_is_refused(
    make_fleet: Callable[..., Fleet],
) -> None:
    fleet = make_fleet(staging_min_free_bytes=1 << 60)  # more than any disk has free
    with pytest.raises(RemoteUnavailableError, match="staging_min_free_bytes"):
        fleet.uploader("car-a").chunk("log-1", claim(0, CHUNK), 0, DATA)
    assert refusals(fleet, "disk") == 1
    assert staged(fleet, "car-a") == []


def age(directory: Path, seconds: float) -> None:
    then = time.time() - seconds
    for path in (*directory.iterdir(), directory):
        os.utime(path, (then, then))


def test_an_abandoned_upload_is_swept_while_the_service_runs_and_frees_its_quota(
    make_fleet: Callable[..., Fleet], good_log: Path
) -> None:
    fleet = make_fleet(max_uploads_per_vehicle=1, abandoned_after_s=3600, sweep_interval_s=0.05)
    up = fleet.uploader("car-a")
    ref = upload_ref(good_log, CHUNK)
    first = next(read_chunks(good_log, CHUNK))[1]
    assert up.chunk("log-1", ref, 0, first).stored
    assert fleet.uploader("car-b").chunk("log-1", ref, 0, first).stored  # stays fresh
    with pytest.raises(RemoteUnavailableError, match="1 uploads open"):
        up.chunk("log-2", ref, 0, first)
    (abandoned,) = [p.parent for p in staged(fleet, "car-a")]
    age(abandoned, 2 * 3600)
    wait_until(
        lambda: fleet.service.metrics.value("visc_ingest_swept_uploads_total") == 1, timeout_s=20.0
    )
    assert not abandoned.exists()
    assert up.status("log-1", ref).state == "unknown"
    assert fleet.uploader("car-b").status("log-1", ref).state == "partial"
    assert up.upload("log-2", good_log, CHUNK).state == "committed"  # its quota is back
    assert up.upload("log-1", good_log, CHUNK).state == "committed"  # and it starts over


def test_open_uploads_are_counted_again_after_a_restart(tmp_path: Path) -> None:
    limits = QuotaLimits(vehicle_uploads=2, vehicle_bytes=10 * GiB, total_bytes=10 * GiB,
                         min_free_bytes=0)  # fmt: skip

    def staging() -> Staging:
        return Staging(tmp_path, quota=StagingQuota(limits, free_bytes_of(tmp_path)))

    first = staging()
    for i in range(2):
        first.write_chunk(
            "car-a", f"log-{i}", claim(i, GiB).log_sha256, 0, DATA,
            hashlib.sha256(DATA).hexdigest(), chunk_size=CHUNK, log_size=GiB,
        )  # fmt: skip
    first.close()
    restarted = staging()
    assert restarted.quota is not None
    usage = restarted.quota.usage("car-a")
    assert (usage.uploads, usage.claimed) == (2, 2 * GiB)
    with pytest.raises(StagingQuotaError) as refused:
        restarted.write_chunk(
            "car-a", "log-9", claim(9, GiB).log_sha256, 0, DATA,
            hashlib.sha256(DATA).hexdigest(), chunk_size=CHUNK, log_size=GiB,
        )  # fmt: skip
    assert refused.value.bound == "vehicle_uploads"
    restarted.remove_upload("car-a", "log-0", claim(0, GiB).log_sha256)
    assert restarted.quota.usage("car-a").uploads == 1
    restarted.close()


def test_chunks_under_the_minimum_size_are_refused_unless_the_log_is_one_chunk(
    fleet: Fleet,
) -> None:
    # 1-byte chunks would cost a journal record and an in-memory entry per byte sent.
    up = fleet.uploader("car-a")
    with pytest.raises(RemoteRefusedError, match="under the minimum of 4096"):
        up.chunk("log-1", UploadRef(claim(0, 0).log_sha256, 10_000, 1), 0, b"x")
    with pytest.raises(RemoteRefusedError, match="under the minimum of 4096"):
        up.commit("log-1", UploadRef(claim(0, 0).log_sha256, 10_000, 100))
    small = b"tiny log"
    ref = UploadRef(hashlib.sha256(small).hexdigest(), len(small), len(small))
    assert up.chunk("log-2", ref, 0, small).stored  # a log smaller than one chunk is fine
    assert staged(fleet, "car-a") == [
        fleet.settings.staging_dir / "car-a/log-2" / ref.log_sha256 / "data"
    ]


def test_an_upload_abandoned_before_a_restart_is_swept_at_start_and_counted(
    make_fleet: Callable[..., Fleet], tmp_path: Path
) -> None:
    fleet = make_fleet()
    assert fleet.uploader("car-a").chunk("log-1", claim(0, 4 * CHUNK), 0, DATA).stored
    fleet.service.close()
    (abandoned,) = [p.parent for p in staged(fleet, "car-a")]
    age(abandoned, 2 * 86400)
    restarted = IngestService(fleet.settings, fleet.store, fleet.catalog)
    try:
        assert not abandoned.exists()
        assert restarted.metrics.value("visc_ingest_swept_uploads_total") == 1
        assert restarted.staging.quota is not None
        assert restarted.staging.quota.usage().uploads == 0
    finally:
        restarted.close()


def test_a_vehicle_refused_by_its_quota_backs_off_keeps_its_log_and_uploads_it_later(
    make_fleet: Callable[..., Fleet], good_log: Path, tmp_path: Path
) -> None:
    fleet = make_fleet(max_uploads_per_vehicle=1)
    blocker = fleet.uploader("car-a")
    blocker.chunk("blocker", claim(0, 4 * CHUNK), 0, DATA)  # car-a's one open upload
    spool = Spool(tmp_path / "edge", "car-a", CHUNK)
    state = spool.add_file(good_log)
    client = IngestClient(fleet.session, fleet.signer("car-a"), 10.0)
    with EdgeUploader(spool, client) as edge:
        refused = edge.step()
        assert refused.outcome == "failed"  # try later: not rejected, not skipped
        assert "staging quota exceeded" in refused.detail
        assert spool.state(state.log).pending
        fleet.service.staging.remove_upload("car-a", "blocker", claim(0, 4 * CHUNK).log_sha256)
        done = edge.step()
    assert (done.outcome, done.detail) == ("done", "committed")
    assert spool.state(state.log).state == "committed"
