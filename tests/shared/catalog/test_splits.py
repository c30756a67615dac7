"""The fleet split table (migration 4) on SQLite and PostgreSQL: a v3 catalog with logs
upgrades to it, a log's first recorded side wins, and the records name their rule."""

from __future__ import annotations

import pytest

from shared.catalog import Catalog, CatalogInputError, SplitPart, open_catalog
from shared.catalog.factory import open_backend
from shared.catalog.schema import MIGRATIONS, migrate, schema_version
from shared.config import CatalogSettings
from tests.shared.catalog.builders import KEY_HEX, log_record, seed_logs


def test_a_v3_catalog_with_logs_upgrades_and_records_the_split(catalog_url: str) -> None:
    backend = open_backend(CatalogSettings(url=catalog_url))
    assert migrate(backend, now=0.0, migrations=MIGRATIONS[:3]) == (1, 2, 3)
    with backend.transaction() as tx:  # the v3 vehicles table, without later columns
        tx.execute(
            "INSERT INTO vehicles (vehicle_id, public_key, created_at) VALUES (?, ?, ?)",
            ("car-1", KEY_HEX, 100.0),
        )
    old = Catalog(backend, clock=lambda: 100.0)
    for i in range(3):
        old.register_log(log_record("car-1", f"log-{i:04d}"))
    old.close()
    with open_catalog(CatalogSettings(url=catalog_url), clock=lambda: 200.0) as upgraded:
        assert schema_version(upgraded.backend) == MIGRATIONS[-1].version
        assert upgraded.list_split() == []
        first = upgraded.record_split(
            [("car-1", "log-0000", "holdout"), ("car-1", "log-0001", SplitPart.TRAIN)], "rule-a"
        )
        assert first[("car-1", "log-0000")].part == SplitPart.HOLDOUT
        again = upgraded.record_split(
            [("car-1", "log-0000", "train"), ("car-1", "log-0002", "train")], "rule-b"
        )
        assert again[("car-1", "log-0000")].part == SplitPart.HOLDOUT  # the first side wins
        assert again[("car-1", "log-0000")].rule == "rule-a"
        assert again[("car-1", "log-0002")].rule == "rule-b"
        assert [r.log_id for r in upgraded.list_split("train")] == ["log-0001", "log-0002"]
        assert {r.created_at for r in upgraded.list_split()} == {200.0}


def test_an_unknown_part_is_refused(catalog: Catalog) -> None:
    seed_logs(catalog, 1)
    with pytest.raises(CatalogInputError, match="split part"):
        catalog.record_split([("car-1", "log-0000", "test")], "rule")
