"""Federated rounds: opened on a registered base, one update per vehicle, then closed."""

from __future__ import annotations

import pytest

from shared.catalog import (
    Catalog,
    CatalogInputError,
    CatalogNotFoundError,
    FedUpdate,
    IllegalTransitionError,
    RoundConflictError,
    RoundState,
    UpdateConflictError,
)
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
    clock.advance(1)
    base.open_round("raflow", "1", round_id="r2")
    base.close_round("r1")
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
