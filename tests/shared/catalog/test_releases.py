"""The release log on each backend: one sequence per model, 1, 2, 3, ..., only for promoted
versions, stored with the record the caller signed, and two issuers never share a number."""

from __future__ import annotations

import threading
from typing import Any

import pytest

from shared.catalog import (
    Catalog,
    CatalogInputError,
    CatalogNotFoundError,
    IllegalTransitionError,
    ModelState,
    open_catalog,
)
from shared.config import CatalogSettings
from tests.shared.catalog.conftest import FakeClock
from tests.shared.catalog.test_models import add


def record(sequence: int, version: str) -> dict[str, Any]:
    return {"sequence": sequence, "version": version, "signature": f"sig-{sequence}"}


def maker(version: str) -> Any:
    return lambda sequence, _issued: record(sequence, version)


def test_each_release_of_a_model_takes_the_next_sequence(
    catalog: Catalog, clock: FakeClock
) -> None:
    assert catalog.latest_release("raflow") is None
    for version in ("1", "2"):
        add(catalog, version)
        catalog.promote_model("raflow", version)
    add(catalog, "9", name="other")
    catalog.promote_model("other", "9")
    first = catalog.issue_release("raflow", "1", maker("1"))
    clock.advance(5)
    second = catalog.issue_release("raflow", "2", maker("2"))
    again = catalog.issue_release("raflow", "1", maker("1"))  # a rollback names an older one
    assert [first.sequence, second.sequence, again.sequence] == [1, 2, 3]
    assert second.issued_at == first.issued_at + 5
    assert catalog.issue_release("other", "9", maker("9")).sequence == 1  # per model
    latest = catalog.latest_release("raflow")
    assert latest is not None
    assert (latest.sequence, latest.version, latest.record) == (3, "1", record(3, "1"))
    assert [r.sequence for r in catalog.list_releases("raflow")] == [1, 2, 3]


def test_only_a_promoted_version_is_released_and_the_record_must_match(
    catalog: Catalog,
) -> None:
    add(catalog, "1")
    with pytest.raises(IllegalTransitionError, match="only a promoted version"):
        catalog.issue_release("raflow", "1", maker("1"))
    with pytest.raises(CatalogNotFoundError):
        catalog.issue_release("raflow", "7", maker("7"))
    catalog.promote_model("raflow", "1")
    with pytest.raises(CatalogInputError, match="must carry sequence 1"):
        catalog.issue_release("raflow", "1", lambda seq, _t: record(seq + 1, "1"))
    assert catalog.latest_release("raflow") is None  # nothing half-written
    catalog.set_model_state("raflow", "1", ModelState.ROLLED_BACK)
    with pytest.raises(IllegalTransitionError):
        catalog.issue_release("raflow", "1", maker("1"))


def test_concurrent_issuers_never_share_a_sequence(catalog_url: str) -> None:
    settings = CatalogSettings(url=catalog_url)
    with open_catalog(settings) as setup:
        add(setup, "1")
        setup.promote_model("raflow", "1")
    got: list[int] = []
    errors: list[BaseException] = []

    def issue() -> None:
        try:
            with open_catalog(settings) as own:
                for _ in range(5):
                    got.append(own.issue_release("raflow", "1", maker("1")).sequence)
        except BaseException as err:  # reported below
            errors.append(err)

    workers = [threading.Thread(target=issue) for _ in range(3)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    assert not errors
    assert sorted(got) == list(range(1, 16))
