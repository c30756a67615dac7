"""The job queue: idempotent enqueue, atomic claims with leases, expiry, retries and failure."""

from __future__ import annotations

import pytest

from shared.catalog import (
    Catalog,
    CatalogInputError,
    CatalogNotFoundError,
    IllegalTransitionError,
    Job,
    JobState,
    LeaseLostError,
)
from shared.errors import InvalidInputError
from tests.shared.catalog.builders import seed_logs
from tests.shared.catalog.conftest import FakeClock

LEASE = 60.0  # the catalog fixture's lease


def claim(catalog: Catalog, worker: str) -> Job:
    job = catalog.claim_job(worker)
    assert job is not None, f"{worker} found no job"
    return job


def test_enqueue_is_idempotent_per_log_and_labeler_version(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    first = catalog.enqueue_job("car-1", "log-0000")
    assert first.state == JobState.QUEUED
    assert (first.attempts, first.max_attempts) == (0, 3)
    assert catalog.enqueue_job("car-1", "log-0000") == first
    other = catalog.enqueue_job("car-1", "log-0000", labeler_version="v-next", max_attempts=5)
    assert other.job_id != first.job_id
    assert other.max_attempts == 5
    assert len(catalog.list_jobs()) == 2


def test_enqueue_needs_a_registered_log(catalog: Catalog) -> None:
    with pytest.raises(CatalogNotFoundError, match="car-1/log-0000"):
        catalog.enqueue_job("car-1", "log-0000")


def test_an_empty_queue_gives_no_job(catalog: Catalog) -> None:
    assert catalog.claim_job("w1") is None


def test_claims_take_the_oldest_job_and_start_a_lease(catalog: Catalog, clock: FakeClock) -> None:
    seed_logs(catalog, 3)
    ids = []
    for i in range(3):
        ids.append(catalog.enqueue_job("car-1", f"log-{i:04d}").job_id)
        clock.advance(1)
    job = claim(catalog, "w1")
    assert job.job_id == ids[0]
    assert job.state == JobState.RUNNING
    assert job.attempts == 1
    assert job.lease_owner == "w1"
    assert job.lease_expires_at == clock.now + LEASE
    assert catalog.get_job(job.job_id) == job
    assert [claim(catalog, "w2").job_id, claim(catalog, "w3").job_id] == ids[1:]
    assert catalog.claim_job("w4") is None


def test_claim_takes_the_time_and_lease_it_is_given(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    job = catalog.claim_job("w1", lease_s=5.0, now=1000.0)
    assert job is not None
    assert (job.lease_expires_at, job.updated_at) == (1005.0, 1000.0)
    with pytest.raises(CatalogInputError, match="lease_s"):
        catalog.claim_job("w1", lease_s=0)


def test_a_running_lease_is_not_claimable_until_it_expires(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    claim(catalog, "w1")
    clock.advance(LEASE - 0.001)
    assert catalog.claim_job("w2") is None
    clock.advance(0.001)
    assert claim(catalog, "w2").lease_owner == "w2"


def test_an_expired_lease_goes_to_another_worker_and_the_first_loses_it(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    first = claim(catalog, "w1")
    clock.advance(LEASE + 1)
    second = claim(catalog, "w2")
    assert second.job_id == first.job_id
    assert second.attempts == 2
    assert "lease of w1 expired on attempt 1" in (second.error or "")
    with pytest.raises(LeaseLostError, match="running under worker w2"):
        catalog.renew_lease(first.job_id, "w1")
    with pytest.raises(LeaseLostError):
        catalog.complete_job(first.job_id, "w1", {"frames": 1})
    with pytest.raises(LeaseLostError):
        catalog.fail_job(first.job_id, "w1", "crashed")
    assert catalog.get_job(first.job_id) == second
    assert catalog.complete_job(second.job_id, "w2", {"frames": 2}).state == JobState.DONE


def test_renewing_keeps_the_job_past_the_first_lease(catalog: Catalog, clock: FakeClock) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    job = claim(catalog, "w1")
    clock.advance(LEASE - 1)
    renewed = catalog.renew_lease(job.job_id, "w1", lease_s=120.0)
    assert renewed.lease_expires_at == clock.now + 120.0
    assert renewed.attempts == 1
    clock.advance(119)
    assert catalog.claim_job("w2") is None


def test_a_lapsed_lease_nobody_took_can_still_be_completed(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    job = claim(catalog, "w1")
    clock.advance(LEASE * 2)
    assert catalog.complete_job(job.job_id, "w1").state == JobState.DONE
    assert catalog.claim_job("w2") is None


def test_completion_records_the_result_and_ends_the_lease(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    job = claim(catalog, "w1")
    clock.advance(5)
    done = catalog.complete_job(job.job_id, "w1", {"frames": 300, "static_share": 0.8})
    assert done.state == JobState.DONE
    assert done.result == {"frames": 300, "static_share": 0.8}
    assert (done.lease_expires_at, done.updated_at) == (None, clock.now)
    with pytest.raises(LeaseLostError, match="the job is done"):
        catalog.complete_job(job.job_id, "w1", {})
    with pytest.raises(LeaseLostError):
        catalog.renew_lease(job.job_id, "w1")


def test_only_the_holder_may_finish_a_job(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    queued = catalog.enqueue_job("car-1", "log-0000")
    with pytest.raises(LeaseLostError, match="the job is queued"):
        catalog.complete_job(queued.job_id, "w1")
    job = claim(catalog, "w1")
    with pytest.raises(LeaseLostError, match="w2 cannot complete"):
        catalog.complete_job(job.job_id, "w2")
    assert catalog.get_job(job.job_id) == job


def test_a_result_that_is_not_json_leaves_the_job_running(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    job = claim(catalog, "w1")
    with pytest.raises(CatalogInputError, match="result"):
        catalog.complete_job(job.job_id, "w1", {"x": {1, 2}})
    assert catalog.get_job(job.job_id) == job


def test_failures_requeue_until_the_attempts_run_out(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    for attempt in (1, 2):
        job = claim(catalog, f"w{attempt}")
        assert job.attempts == attempt
        requeued = catalog.fail_job(job.job_id, f"w{attempt}", f"VIO diverged #{attempt}")
        assert requeued.state == JobState.QUEUED
        assert (requeued.lease_owner, requeued.error) == (None, f"VIO diverged #{attempt}")
    last = claim(catalog, "w3")
    failed = catalog.fail_job(last.job_id, "w3", "VIO diverged #3")
    assert failed.state == JobState.FAILED
    assert (failed.attempts, failed.error, failed.lease_owner) == (3, "VIO diverged #3", "w3")
    assert catalog.claim_job("w4") is None


def test_a_failure_without_retry_fails_at_once(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000")
    job = claim(catalog, "w1")
    failed = catalog.fail_job(job.job_id, "w1", "no radar topic", retry=False)
    assert (failed.state, failed.attempts) == (JobState.FAILED, 1)
    with pytest.raises(CatalogInputError, match="error message"):
        catalog.fail_job(job.job_id, "w1", "")


def test_an_expired_lease_on_the_last_attempt_fails_the_job(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 2)
    poison = catalog.enqueue_job("car-1", "log-0000", max_attempts=1)
    clock.advance(1)
    healthy = catalog.enqueue_job("car-1", "log-0001")
    assert claim(catalog, "w1").job_id == poison.job_id
    clock.advance(LEASE + 1)
    assert claim(catalog, "w2").job_id == healthy.job_id
    failed = catalog.get_job(poison.job_id)
    assert failed is not None
    assert failed.state == JobState.FAILED
    assert failed.error == "lease of w1 expired on the last attempt (1 of 1)"


def test_an_operator_can_requeue_a_failed_job_only(catalog: Catalog) -> None:
    seed_logs(catalog, 2)
    job = catalog.enqueue_job("car-1", "log-0000", max_attempts=1)
    assert catalog.requeue_job(job.job_id) == job  # queued: no-op
    claimed = claim(catalog, "w1")
    with pytest.raises(IllegalTransitionError, match="is running"):
        catalog.requeue_job(job.job_id)
    catalog.fail_job(claimed.job_id, "w1", "boom")
    again = catalog.requeue_job(job.job_id)
    assert (again.state, again.attempts, again.error) == (JobState.QUEUED, 0, "boom")
    done = claim(catalog, "w2")
    catalog.complete_job(done.job_id, "w2")
    with pytest.raises(IllegalTransitionError, match="is done"):
        catalog.requeue_job(job.job_id)
    with pytest.raises(CatalogNotFoundError):
        catalog.requeue_job(999_999)


def test_unknown_jobs_are_none_or_not_found(catalog: Catalog) -> None:
    assert catalog.get_job(424242) is None
    for call in (catalog.renew_lease, catalog.complete_job):
        with pytest.raises(CatalogNotFoundError, match="424242"):
            call(424242, "w1")


def test_jobs_are_counted_and_listed_by_state(catalog: Catalog, clock: FakeClock) -> None:
    seed_logs(catalog, 4)
    for i in range(4):
        catalog.enqueue_job("car-1", f"log-{i:04d}")
        clock.advance(1)
    done = claim(catalog, "w1")
    catalog.complete_job(done.job_id, "w1")
    failed = claim(catalog, "w1")
    catalog.fail_job(failed.job_id, "w1", "bad", retry=False)
    running = claim(catalog, "w1")
    assert catalog.job_counts() == {"queued": 1, "running": 1, "done": 1, "failed": 1}
    assert [j.job_id for j in catalog.list_jobs(state="running")] == [running.job_id]
    assert [j.state for j in catalog.list_jobs()] == ["done", "failed", "running", "queued"]
    assert len(catalog.list_jobs(limit=3)) == 3
    with pytest.raises(CatalogInputError, match="unknown job state"):
        catalog.list_jobs(state="paused")


def test_an_empty_queue_counts_zero_in_every_state(catalog: Catalog) -> None:
    assert catalog.job_counts() == {"queued": 0, "running": 0, "done": 0, "failed": 0}


def test_a_claim_for_a_labeler_version_takes_only_that_versions_jobs(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 2)
    v2 = catalog.enqueue_job("car-1", "log-0000", labeler_version="v2")
    clock.advance(1)
    v1 = catalog.enqueue_job("car-1", "log-0001", labeler_version="v1")
    job = catalog.claim_job("w1", labeler_version="v1")
    assert job is not None
    assert (job.job_id, job.labeler_version) == (v1.job_id, "v1")
    assert catalog.claim_job("w2", labeler_version="v1") is None
    untouched = catalog.get_job(v2.job_id)
    assert untouched is not None
    assert (untouched.state, untouched.attempts) == (JobState.QUEUED, 0)
    assert claim(catalog, "w3").job_id == v2.job_id  # no version: any job


def test_an_expired_lease_is_reclaimed_only_by_a_worker_of_its_version(
    catalog: Catalog, clock: FakeClock
) -> None:
    seed_logs(catalog, 1)
    catalog.enqueue_job("car-1", "log-0000", labeler_version="v2")
    first = catalog.claim_job("w1", labeler_version="v2")
    assert first is not None
    clock.advance(LEASE + 1)
    assert catalog.claim_job("w2", labeler_version="v1") is None
    again = catalog.claim_job("w3", labeler_version="v2")
    assert again is not None
    assert (again.job_id, again.attempts, again.lease_owner) == (first.job_id, 2, "w3")


def test_a_claim_refuses_a_malformed_labeler_version(catalog: Catalog) -> None:
    with pytest.raises(InvalidInputError, match="labeler version"):
        catalog.claim_job("w1", labeler_version="v 1; DROP")


def test_open_jobs_counts_the_open_states_and_the_running_leases(
    catalog: Catalog, clock: FakeClock
) -> None:
    empty = catalog.open_jobs()
    assert empty.counts == {"queued": 0, "running": 0, "failed": 0}
    assert (empty.oldest_renewal, empty.expired_leases) == (None, 0)

    seed_logs(catalog, 4)
    for i in range(4):
        catalog.enqueue_job("car-1", f"log-{i:04d}")
    first = claim(catalog, "w1")
    claimed_at = clock.now
    clock.advance(10.0)
    second = claim(catalog, "w2")
    catalog.complete_job(second.job_id, "w2")

    at_claim = catalog.open_jobs()
    assert at_claim.counts == {"queued": 2, "running": 1, "failed": 0}
    assert at_claim.oldest_renewal == pytest.approx(claimed_at)
    assert at_claim.expired_leases == 0
    assert catalog.open_jobs(claimed_at + LEASE + 1).expired_leases == 1
    assert first.state == JobState.RUNNING
