"""Federated rounds: opened on a registered base, one update per vehicle, then closed."""

from __future__ import annotations

import sqlite3
import threading

import psycopg
import pytest

from shared.catalog import (
    Catalog,
    CatalogInputError,
    CatalogNotFoundError,
    FedUpdate,
    IllegalTransitionError,
    RoundBusyError,
    RoundConflictError,
    RoundState,
    UpdateConflictError,
    open_catalog,
)
from shared.config import CatalogSettings
from tests.shared.catalog.builders import KEY_HEX, digest
from tests.shared.catalog.conftest import FakeClock


@pytest.fixture
def base(catalog: Catalog) -> Catalog:
    """A catalog with model raflow 1 and vehicles car-1 and car-2."""
    catalog.add_model("raflow", "1", digest("raflow 1"), "models/raflow/1/model.safetensors")
    for vid in ("car-1", "car-2"):
        catalog.add_vehicle(vid, KEY_HEX)
    return catalog


def update(catalog: Catalog, round_id: str, vehicle: str, seed: str = "a") -> bool:
    return catalog.add_update(
        round_id, vehicle, f"fed/{round_id}/{vehicle}.safetensors", digest(seed), 120
    )


def test_a_round_opens_on_a_registered_base_model(base: Catalog, clock: FakeClock) -> None:
    opened = base.open_round("raflow", "1", round_id="r0001")
    assert (opened.state, opened.created_at, opened.closed_at) == (RoundState.OPEN, clock.now, None)
    assert base.get_round("r0001") == opened
    assert base.open_round("raflow", "1", round_id="r0001") == opened
    base.close_round("r0001")
    generated = base.open_round("raflow", "1")
    assert len(generated.round_id) == 32
    base.add_model("raflow", "2", digest("raflow 2"), "models/raflow/2/model.safetensors")
    with pytest.raises(RoundConflictError, match="r0001"):
        base.open_round("raflow", "2", round_id="r0001")
    with pytest.raises(CatalogNotFoundError, match="raflow 9"):
        base.open_round("raflow", "9")


def test_updates_are_idempotent_per_vehicle(base: Catalog, clock: FakeClock) -> None:
    base.open_round("raflow", "1", round_id="r1")
    assert update(base, "r1", "car-2") is True
    assert update(base, "r1", "car-1") is True
    assert update(base, "r1", "car-1") is False
    with pytest.raises(UpdateConflictError, match="car-1"):
        update(base, "r1", "car-1", seed="different")
    assert base.list_updates("r1") == [
        FedUpdate("r1", v, f"fed/r1/{v}.safetensors", digest("a"), 120, clock.now)
        for v in ("car-1", "car-2")
    ]


def test_updates_need_an_open_round_a_vehicle_and_samples(base: Catalog) -> None:
    with pytest.raises(CatalogNotFoundError, match="no round r1"):
        update(base, "r1", "car-1")
    base.open_round("raflow", "1", round_id="r1")
    with pytest.raises(CatalogNotFoundError, match="ghost"):
        update(base, "r1", "ghost")
    with pytest.raises(CatalogInputError, match="n_samples"):
        base.add_update("r1", "car-1", "fed/r1/car-1.safetensors", digest("a"), 0)
    base.aggregate_round("r1", {"n_updates": 0})
    with pytest.raises(IllegalTransitionError, match="only while open"):
        update(base, "r1", "car-1")
    assert base.list_updates("r1") == []


def test_a_round_is_aggregated_then_closed_with_its_summary(
    base: Catalog, clock: FakeClock
) -> None:
    base.open_round("raflow", "1", round_id="r1")
    update(base, "r1", "car-1")
    aggregated = base.aggregate_round("r1", {"n_updates": 1, "candidate": "2"})
    assert (aggregated.state, aggregated.summary) == (
        RoundState.AGGREGATED, {"n_updates": 1, "candidate": "2"},
    )  # fmt: skip
    assert base.aggregate_round("r1") == aggregated
    clock.advance(60)
    closed = base.close_round("r1", {"promoted": False})
    assert (closed.state, closed.closed_at) == (RoundState.CLOSED, clock.now)
    assert closed.summary == {"n_updates": 1, "candidate": "2", "promoted": False}
    assert base.close_round("r1") == closed
    with pytest.raises(IllegalTransitionError, match="is closed; it cannot become aggregated"):
        base.aggregate_round("r1")


def test_an_open_round_can_be_closed_directly(base: Catalog) -> None:
    base.open_round("raflow", "1", round_id="r1")
    assert base.close_round("r1").state == RoundState.CLOSED
    with pytest.raises(CatalogNotFoundError):
        base.close_round("r2")


def test_rounds_are_listed_by_model_and_state(base: Catalog, clock: FakeClock) -> None:
    base.open_round("raflow", "1", round_id="r1")
    base.close_round("r1")
    clock.advance(1)
    base.open_round("raflow", "1", round_id="r2")
    assert [r.round_id for r in base.list_rounds()] == ["r1", "r2"]
    assert [r.round_id for r in base.list_rounds("raflow", state="open")] == ["r2"]
    assert base.list_rounds(model_name="other") == []


def test_a_round_opens_with_its_summary_and_keeps_it_to_the_end(base: Catalog) -> None:
    spec = {"round_id": "r1", "min_pairs": 16, "closes_at": "2026-12-13T15:10:00Z"}
    opened = base.open_round("raflow", "1", round_id="r1", summary={"spec": spec})
    assert opened.summary == {"spec": spec}
    assert base.get_round("r1") == opened
    # Opening it again returns it unchanged, whatever summary comes with the second call.
    assert base.open_round("raflow", "1", round_id="r1", summary={"spec": {}}) == opened
    base.aggregate_round("r1", {"n_updates": 0})
    closed = base.close_round("r1", {"outcome": "abandoned"})
    assert closed.summary == {"spec": spec, "n_updates": 0, "outcome": "abandoned"}


def test_a_summary_that_is_not_json_is_refused_and_opens_nothing(base: Catalog) -> None:
    with pytest.raises(CatalogInputError, match="summary"):
        base.open_round("raflow", "1", round_id="r1", summary={"x": float("nan")})
    assert base.get_round("r1") is None


def test_a_model_has_one_open_round_at_a_time(base: Catalog) -> None:
    base.open_round("raflow", "1", round_id="r1")
    with pytest.raises(RoundBusyError, match="round r1 of model raflow is open") as busy:
        base.open_round("raflow", "1", round_id="r2")
    assert isinstance(busy.value, RoundConflictError)
    assert busy.value.exit_code == 6
    base.add_model("raflow", "2", digest("raflow 2"), "models/raflow/2/model.safetensors")
    with pytest.raises(RoundBusyError):  # a newer base of the same model is the same model
        base.open_round("raflow", "2", round_id="r2")
    assert base.open_round("raflow", "1", round_id="r1").state == RoundState.OPEN  # idempotent
    base.add_model("other", "1", digest("other 1"), "models/other/1/model.safetensors")
    assert base.open_round("other", "1", round_id="o1").state == RoundState.OPEN
    # Only an open round blocks: once r1 is aggregated (intake closed) the next one may open.
    base.aggregate_round("r1")
    assert base.open_round("raflow", "2", round_id="r2").state == RoundState.OPEN
    assert base.get_round("r2") is not None
    assert [r.round_id for r in base.list_rounds(state="open")] == ["o1", "r2"]


def test_the_database_refuses_a_second_open_round_written_around_open_round(
    base: Catalog,
) -> None:
    base.open_round("raflow", "1", round_id="r1")
    refused = pytest.raises((sqlite3.IntegrityError, psycopg.IntegrityError))
    with refused, base.backend.transaction() as tx:
        tx.execute(
            "INSERT INTO fed_rounds (round_id, model_name, base_version, state, created_at, "
            "summary) VALUES ('r2', 'raflow', '1', 'open', 0, '{}')"
        )
    assert [r.round_id for r in base.list_rounds()] == ["r1"]


def test_runners_opening_rounds_of_a_model_at_once_open_exactly_one(
    base: Catalog, catalog_url: str
) -> None:
    racers = 6
    start = threading.Barrier(racers)
    opened: list[str] = []
    busy: list[str] = []
    errors: list[BaseException] = []

    def runner(i: int) -> None:
        # Each its own connection, as separate trainer hosts would be.
        with open_catalog(CatalogSettings(url=catalog_url)) as mine:
            start.wait(timeout=30)
            try:
                opened.append(mine.open_round("raflow", "1", round_id=f"r{i}").round_id)
            except RoundBusyError:
                busy.append(f"r{i}")
            except BaseException as err:  # reported below
                errors.append(err)

    threads = [threading.Thread(target=runner, args=(i,)) for i in range(racers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert errors == []
    assert len(opened) == 1
    assert len(busy) == racers - 1
    assert [r.round_id for r in base.list_rounds("raflow")] == opened
