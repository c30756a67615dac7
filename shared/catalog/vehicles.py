"""Vehicles, the ed25519 keys their uploads are verified with, and whether they upload logs."""

from __future__ import annotations

import base64
import binascii

from shared.catalog.backend import Row
from shared.catalog.core import CatalogCore
from shared.catalog.dialect import insert_sql
from shared.catalog.errors import CatalogInputError, CatalogNotFoundError, VehicleExistsError
from shared.catalog.records import Vehicle
from shared.ids import vehicle_id as check_vehicle_id

_KEY_BYTES = 32


def normalize_public_key(key: str | bytes) -> str:
    """An ed25519 public key given as 32 raw bytes, hex or base64, as lower-case hex."""
    raw: bytes | None = None
    if isinstance(key, bytes):
        raw = key
    elif isinstance(key, str):
        stripped = key.strip()
        try:
            raw = bytes.fromhex(stripped)
        except ValueError:
            try:
                padded = stripped + "=" * (-len(stripped) % 4)
                raw = base64.b64decode(padded.replace("-", "+").replace("_", "/"), validate=True)
            except (binascii.Error, ValueError):
                raw = None
    if raw is None or len(raw) != _KEY_BYTES:
        raise CatalogInputError(
            "public key must be an ed25519 key of 32 bytes, given raw, as 64 hex digits or "
            f"in base64; got {key!r:.80}"
        )
    return raw.hex()


def vehicle_from_row(row: Row) -> Vehicle:
    """A :class:`Vehicle` from its table row."""
    return Vehicle(
        vehicle_id=row["vehicle_id"],
        public_key=row["public_key"],
        created_at=row["created_at"],
        disabled=bool(row["disabled"]),
        description=row["description"],
        uploads=row["uploads"] == "on",
    )


def _policy(uploads: bool) -> str:
    if not isinstance(uploads, bool):
        raise CatalogInputError(f"uploads must be true or false, got {uploads!r}")
    return "on" if uploads else "off"


class VehicleTable(CatalogCore):
    """The ``vehicles`` table."""

    def add_vehicle(
        self,
        vehicle_id: str,
        public_key: str | bytes,
        description: str = "",
        *,
        uploads: bool = True,
    ) -> Vehicle:
        """Register a vehicle; registering it again with the same key returns it unchanged.

        ``uploads=False`` registers it in the no-upload fleet mode (ingest refuses its logs).

        Raises:
            VehicleExistsError: the id is registered with a different key, or with the other
                upload policy (change that with :meth:`set_vehicle_uploads`, never silently).
        """
        vid = check_vehicle_id(vehicle_id)
        key = normalize_public_key(public_key)
        policy = _policy(uploads)
        if not isinstance(description, str):
            raise CatalogInputError(f"vehicle {vid}: description must be a string")
        columns = ("vehicle_id", "public_key", "description", "disabled", "uploads", "created_at")
        with self._tx() as tx:
            tx.execute(
                insert_sql("vehicles", columns, conflict=("vehicle_id",)),
                (vid, key, description, False, policy, self._now()),
            )
            row = tx.one("SELECT * FROM vehicles WHERE vehicle_id = ?", (vid,))
        if row is None:  # pragma: no cover - the row was just written or already there
            raise CatalogNotFoundError(f"vehicle {vid} vanished while being registered")
        vehicle = vehicle_from_row(row)
        if vehicle.public_key != key:
            raise VehicleExistsError(f"vehicle {vid} is already registered with another public key")
        if vehicle.uploads != uploads:
            raise VehicleExistsError(
                f"vehicle {vid} is already registered with log uploads "
                f"{_policy(vehicle.uploads)}; change that with `visc vehicle set {vid} --uploads "
                f"{policy}`"
            )
        return vehicle

    def get_vehicle(self, vehicle_id: str) -> Vehicle | None:
        """The vehicle, or None when it is not registered."""
        with self._tx(write=False) as tx:
            row = tx.one("SELECT * FROM vehicles WHERE vehicle_id = ?", (vehicle_id,))
        return None if row is None else vehicle_from_row(row)

    def list_vehicles(self) -> list[Vehicle]:
        """Every vehicle, by id."""
        with self._tx(write=False) as tx:
            rows = tx.all("SELECT * FROM vehicles ORDER BY vehicle_id")
        return [vehicle_from_row(r) for r in rows]

    def set_vehicle_disabled(self, vehicle_id: str, disabled: bool) -> Vehicle:
        """Disable (or re-enable) a vehicle; ingest refuses uploads from a disabled one."""
        return self._set_vehicle(vehicle_id, "disabled", bool(disabled))

    def set_vehicle_uploads(self, vehicle_id: str, uploads: bool) -> Vehicle:
        """Let a vehicle upload its logs (True) or put it in the no-upload mode (False)."""
        return self._set_vehicle(vehicle_id, "uploads", _policy(uploads))

    def _set_vehicle(self, vehicle_id: str, column: str, value: object) -> Vehicle:
        with self._tx() as tx:
            sql = f"UPDATE vehicles SET {column} = ? WHERE vehicle_id = ?"  # column: ours
            tx.execute(sql, (value, vehicle_id))
            row = tx.one("SELECT * FROM vehicles WHERE vehicle_id = ?", (vehicle_id,))
        if row is None:
            raise CatalogNotFoundError(f"no vehicle {vehicle_id!r} in catalog {self.url}")
        return vehicle_from_row(row)
