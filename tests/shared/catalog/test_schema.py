"""Schema migrations: applied once at open, forward only, safe when several open at once."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from shared.catalog import Catalog, RoundBusyError, RoundState, SchemaVersionError, open_catalog
from shared.catalog.factory import open_backend
from shared.catalog.schema import MIGRATIONS, Migration, migrate, schema_version
from shared.config import CatalogSettings
from tests.shared.catalog.builders import KEY_HEX, digest

LATEST = MIGRATIONS[-1].version
EXTRA = Migration(LATEST + 1, "test-only table", ("CREATE TABLE extra (x {bigint} NOT NULL)",))


def applied_versions(url: str) -> list[int]:
    backend = open_backend(CatalogSettings(url=url))
    try:
        with backend.transaction(write=False) as tx:
            rows = tx.all("SELECT version FROM schema_version ORDER BY version")
    finally:
        backend.close()
    return [int(r["version"]) for r in rows]


def test_opening_twice_applies_nothing_the_second_time(catalog_url: str) -> None:
    settings = CatalogSettings(url=catalog_url)
    with open_catalog(settings) as first:
        first.add_vehicle("car-1", KEY_HEX)
    with open_catalog(settings) as second:
        assert [v.vehicle_id for v in second.list_vehicles()] == ["car-1"]
        assert migrate(second.backend, now=0.0) == ()
        assert schema_version(second.backend) == LATEST
    assert applied_versions(catalog_url) == [m.version for m in MIGRATIONS]


def test_a_forward_migration_is_applied_once_to_an_existing_catalog(catalog: Catalog) -> None:
    catalog.add_vehicle("car-1", KEY_HEX)
    assert migrate(catalog.backend, now=1.0, migrations=(*MIGRATIONS, EXTRA)) == (EXTRA.version,)
    assert migrate(catalog.backend, now=2.0, migrations=(*MIGRATIONS, EXTRA)) == ()
    with catalog.backend.transaction() as tx:
        tx.execute("INSERT INTO extra (x) VALUES (?)", (2**40,))
        assert tx.one("SELECT x FROM extra") == {"x": 2**40}
    assert catalog.get_vehicle("car-1") is not None


def test_a_catalog_written_by_newer_code_is_refused(catalog_url: str) -> None:
    backend = open_backend(CatalogSettings(url=catalog_url))
    migrate(backend, now=0.0, migrations=(*MIGRATIONS, EXTRA))
    backend.close()
    with pytest.raises(SchemaVersionError, match=f"schema version {EXTRA.version}, newer"):
        open_catalog(CatalogSettings(url=catalog_url))


def open_at_once(url: str, openers: int = 6) -> list[BaseException]:
    """Open (and close) the catalog at ``url`` from ``openers`` threads at once; their errors."""
    start = threading.Barrier(openers)
    errors: list[BaseException] = []

    def opener() -> None:
        try:
            start.wait()
            open_catalog(CatalogSettings(url=url)).close()
        except BaseException as err:  # reported by the caller
            errors.append(err)

    threads = [threading.Thread(target=opener) for _ in range(openers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return errors


def test_concurrent_first_opens_migrate_exactly_once(catalog_url: str) -> None:
    assert open_at_once(catalog_url) == []
    assert applied_versions(catalog_url) == [m.version for m in MIGRATIONS]


def test_new_sqlite_catalogs_opened_by_six_threads_at_once_all_open(tmp_path: Path) -> None:
    # the switch to WAL answered "database is locked" at once while another opener migrated
    # (about 1 trial in 30 failed before the retry); 40 fresh files make that a near-certain catch
    failures = [
        err
        for trial in range(40)
        for err in open_at_once(f"sqlite:///{tmp_path / f'catalog-{trial}.sqlite'}")
    ]
    assert failures == []


def test_a_v2_catalog_upgrades_to_one_open_round_per_model(catalog_url: str) -> None:
    backend = open_backend(CatalogSettings(url=catalog_url))
    assert migrate(backend, now=0.0, migrations=MIGRATIONS[:2]) == (1, 2)
    old = Catalog(backend, clock=lambda: 100.0)
    for model in ("raflow", "other"):
        old.add_model(model, "1", digest(model), f"models/{model}/1/model.safetensors")
    old.open_round("raflow", "1", round_id="r-old", summary={"spec": {"min_pairs": 16}})
    # Two runners that opened at once under v2: a second open round of the same model.
    with backend.transaction() as tx:
        for rid, model, at, summary in (
            ("r-new", "raflow", 200.0, "{}"), ("r-empty", "raflow", 150.0, "{}"),
            ("o-1", "other", 50.0, '{"spec": {}}'),
        ):  # fmt: skip
            tx.execute(
                "INSERT INTO fed_rounds (round_id, model_name, base_version, state, created_at, "
                "summary) VALUES (?, ?, '1', 'open', ?, ?)",
                (rid, model, at, summary),
            )
    old.close()
    with open_catalog(CatalogSettings(url=catalog_url)) as upgraded:
        assert schema_version(upgraded.backend) == LATEST
        rounds = {r.round_id: r for r in upgraded.list_rounds()}
        assert {rid: r.state for rid, r in rounds.items()} == {
            "r-old": RoundState.CLOSED, "r-empty": RoundState.CLOSED,
            "r-new": RoundState.OPEN, "o-1": RoundState.OPEN,
        }  # fmt: skip
        assert rounds["r-old"].closed_at == rounds["r-empty"].closed_at == 200.0
        assert rounds["r-old"].summary["spec"] == {"min_pairs": 16}
        for rid in ("r-old", "r-empty"):
            assert rounds[rid].summary["outcome"] == "abandoned"
            assert "migration 3" in rounds[rid].summary["message"]
        assert rounds["r-new"].summary == {}
        assert rounds["o-1"].summary == {"spec": {}}
        with pytest.raises(RoundBusyError, match="r-new"):
            upgraded.open_round("raflow", "1", round_id="r-next")
