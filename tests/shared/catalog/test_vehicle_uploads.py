"""Each vehicle's log upload policy (migration 5): on by default, off is the no-upload mode."""

from __future__ import annotations

import pytest

from shared.catalog import (
    Catalog,
    CatalogInputError,
    CatalogNotFoundError,
    VehicleExistsError,
    open_catalog,
)
from shared.catalog.factory import open_backend
from shared.catalog.schema import MIGRATIONS, migrate, schema_version
from shared.config import CatalogSettings
from tests.shared.catalog.builders import KEY_HEX


def test_a_vehicle_uploads_its_logs_unless_registered_without(catalog: Catalog) -> None:
    assert catalog.add_vehicle("car-1", KEY_HEX).uploads is True
    kept = catalog.add_vehicle("car-2", KEY_HEX, uploads=False)
    assert kept.uploads is False
    assert catalog.get_vehicle("car-2") == kept
    assert [(v.vehicle_id, v.uploads) for v in catalog.list_vehicles()] == [
        ("car-1", True),
        ("car-2", False),
    ]


def test_the_policy_is_switched_both_ways_and_kept_apart_from_disabled(catalog: Catalog) -> None:
    catalog.add_vehicle("car-1", KEY_HEX)
    off = catalog.set_vehicle_uploads("car-1", False)
    assert (off.uploads, off.disabled) == (False, False)
    assert catalog.get_vehicle("car-1").uploads is False  # type: ignore[union-attr]
    disabled = catalog.set_vehicle_disabled("car-1", True)
    assert (disabled.uploads, disabled.disabled) == (False, True)
    on = catalog.set_vehicle_uploads("car-1", True)
    assert (on.uploads, on.disabled) == (True, True)


def test_registering_again_with_the_other_policy_is_refused(catalog: Catalog) -> None:
    catalog.add_vehicle("car-1", KEY_HEX, uploads=False)
    assert catalog.add_vehicle("car-1", KEY_HEX, uploads=False).uploads is False
    with pytest.raises(VehicleExistsError, match=r"log uploads off.*--uploads on"):
        catalog.add_vehicle("car-1", KEY_HEX)
    assert catalog.get_vehicle("car-1").uploads is False  # type: ignore[union-attr]


def test_bad_policy_values_and_unknown_vehicles(catalog: Catalog) -> None:
    catalog.add_vehicle("car-1", KEY_HEX)
    with pytest.raises(CatalogInputError, match="true or false"):
        catalog.set_vehicle_uploads("car-1", "off")  # type: ignore[arg-type]
    with pytest.raises(CatalogInputError, match="true or false"):
        catalog.add_vehicle("car-2", KEY_HEX, uploads=0)  # type: ignore[arg-type]
    with pytest.raises(CatalogNotFoundError, match="nobody"):
        catalog.set_vehicle_uploads("nobody", False)


def test_the_database_holds_only_on_or_off(catalog: Catalog) -> None:
    catalog.add_vehicle("car-1", KEY_HEX)
    refused = pytest.raises(Exception, match=r"(?i)check|constraint")
    with refused, catalog.backend.transaction() as tx:
        tx.execute("UPDATE vehicles SET uploads = 'maybe' WHERE vehicle_id = 'car-1'")
    assert catalog.get_vehicle("car-1").uploads is True  # type: ignore[union-attr]


def test_migration_5_keeps_every_vehicle_registered_before_uploading(catalog_url: str) -> None:
    backend = open_backend(CatalogSettings(url=catalog_url))
    try:
        before = tuple(m for m in MIGRATIONS if m.version < 5)
        migrate(backend, now=0.0, migrations=before)
        assert schema_version(backend) == 4
        with backend.transaction() as tx:
            tx.execute(
                "INSERT INTO vehicles (vehicle_id, public_key, description, disabled, created_at) "
                "VALUES (?, ?, ?, ?, ?)",
                ("old-car", KEY_HEX, "from schema 4", True, 1.0),
            )
    finally:
        backend.close()
    with open_catalog(CatalogSettings(url=catalog_url)) as catalog:
        assert schema_version(catalog.backend) == MIGRATIONS[-1].version
        old = catalog.get_vehicle("old-car")
        assert old is not None
        assert (old.uploads, old.disabled, old.description) == (True, True, "from schema 4")
