"""The held-out split: deterministic by log id hash, recorded in the catalog (SQLite and
PostgreSQL), and kept once recorded whatever fraction a later round asks for."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.catalog import DEFAULT_LABELER_VERSION, Catalog, CatalogNotFoundError, SplitPart
from shared.store import ObjectStore
from tests.trainer.fleet.conftest import add_logs, fraction_holding_out, names
from trainer.fleet import assign, hash_fraction, hash_part, select_fleet, split_rule
from trainer.fleet.split import FIRST_RULE


def test_the_split_is_by_hash_recorded_and_never_changes(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path]
) -> None:
    logs = names(6)
    add_logs(catalog, file_store, drive, logs)
    fraction = fraction_holding_out(logs, 2)
    fleet = select_fleet(catalog, DEFAULT_LABELER_VERSION)
    first = assign(catalog, fleet, fraction)
    assert len(first.holdout) == 2
    assert len(first.train) == 4
    assert {f.name for f in first.holdout} == {
        f.name for f in fleet if hash_part(f, fraction) == SplitPart.HOLDOUT
    }
    recorded = {(r.vehicle_id, r.log_id): r for r in catalog.list_split()}
    assert len(recorded) == 6
    assert {r.rule for r in recorded.values()} == {split_rule(fraction)}
    held = catalog.list_split(SplitPart.HOLDOUT)
    assert sorted(f"{r.vehicle_id}/{r.log_id}" for r in held) == sorted(
        f.name for f in first.holdout
    )
    # A later round with a larger fraction keeps every recorded side; new logs get the new rule.
    add_logs(catalog, file_store, drive, names(2, start=6))
    again = assign(catalog, select_fleet(catalog, DEFAULT_LABELER_VERSION), 0.99)
    assert {f.name for f in first.holdout} <= {f.name for f in again.holdout}
    assert {f.name for f in first.train} <= {f.name for f in again.train}
    rules = {(r.vehicle_id, r.log_id): r.rule for r in catalog.list_split()}
    new = [f for f in again.train + again.holdout if f.log_id in ("log-006", "log-007")]
    assert len(new) == 2
    for f in new:
        assert rules[(f.vehicle_id, f.log_id)] == split_rule(0.99)
        assert (f in again.holdout) == (hash_part(f, 0.99) == SplitPart.HOLDOUT)


def test_selection_takes_stored_logs_with_labels_of_the_version(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path]
) -> None:
    add_logs(catalog, file_store, drive, names(3))
    add_logs(catalog, file_store, drive, [("car-c", "log-old")], labeler_version="v0")
    catalog.quarantine_log("car-b", "log-000", ["test: bad"])
    assert [f.name for f in select_fleet(catalog, DEFAULT_LABELER_VERSION)] == [
        "car-a/log-001",
        "car-b/log-002",
    ]
    assert [f.name for f in select_fleet(catalog, "v0")] == ["car-c/log-old"]


def test_recording_the_split_of_an_unknown_log_is_refused(catalog: Catalog) -> None:
    with pytest.raises(CatalogNotFoundError, match="car-x/log-1"):
        catalog.record_split([("car-x", "log-1", "train")], "rule")


def test_a_fleet_with_no_log_below_the_fraction_holds_out_its_smallest_hash(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path]
) -> None:
    add_logs(catalog, file_store, drive, names(3))
    fleet = select_fleet(catalog, DEFAULT_LABELER_VERSION)
    split = assign(catalog, fleet, 1e-12)  # no log hashes below this
    smallest = min(fleet, key=lambda f: hash_fraction(f.name))
    assert split.holdout == (smallest,)
    rules = {r.log_id: r.rule for r in catalog.list_split()}
    assert rules[smallest.log_id] == FIRST_RULE
    # From then on the hash rule alone decides: a new log is trained on.
    add_logs(catalog, file_store, drive, names(1, start=3))
    again = assign(catalog, select_fleet(catalog, DEFAULT_LABELER_VERSION), 1e-12)
    assert again.holdout == (smallest,)
    assert len(again.train) == 3
