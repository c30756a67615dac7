"""The fleet trainer's held-out split: one side (``train`` or ``holdout``) per log, kept forever.

A log's side is recorded the first time a fleet round sees it and never changes afterwards:
recording again (another round, another rule) keeps the first assignment, so a log that was
once held out for validation is never trained on, even if the split's fraction changes.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from shared.catalog.backend import Row
from shared.catalog.core import CatalogCore, enum_value, select_sql, text
from shared.catalog.dialect import insert_sql
from shared.catalog.errors import CatalogNotFoundError

_COLUMNS: Final = ("vehicle_id", "log_id", "part", "rule", "created_at")


class SplitPart(StrEnum):
    """Which side of the fleet split a log is on."""

    TRAIN = "train"
    HOLDOUT = "holdout"


@dataclass(frozen=True)
class SplitRecord:
    """One log's recorded side, the rule that chose it, and when."""

    vehicle_id: str
    log_id: str
    part: SplitPart
    rule: str
    created_at: float


def split_from_row(row: Row) -> SplitRecord:
    """A :class:`SplitRecord` from its table row."""
    return SplitRecord(
        vehicle_id=row["vehicle_id"],
        log_id=row["log_id"],
        part=SplitPart(row["part"]),
        rule=row["rule"],
        created_at=float(row["created_at"]),
    )


class FleetSplitTable(CatalogCore):
    """The ``fleet_split`` table (migration 4)."""

    def record_split(
        self, assignments: Iterable[tuple[str, str, SplitPart | str]], rule: str
    ) -> dict[tuple[str, str], SplitRecord]:
        """Record each ``(vehicle_id, log_id, part)`` not recorded yet; return the recorded
        sides of those logs (the earlier record wins where one exists), in one transaction.

        Raises:
            CatalogNotFoundError: a log is not registered.
        """
        now = self._now()
        rule = text(rule, "split rule", 200)
        rows = [
            (vehicle, log, enum_value(SplitPart, part, "split part").value, rule, now)
            for vehicle, log, part in assignments
        ]
        recorded: dict[tuple[str, str], SplitRecord] = {}
        with self._tx() as tx:
            for row in rows:
                if (
                    tx.one("SELECT 1 AS x FROM logs WHERE vehicle_id = ? AND log_id = ?", row[:2])
                    is None
                ):
                    raise CatalogNotFoundError(
                        f"cannot record the split of {row[0]}/{row[1]}: no such log in "
                        f"catalog {self.url}"
                    )
                tx.execute(insert_sql("fleet_split", _COLUMNS, conflict=_COLUMNS[:2]), row)
                found = tx.one(
                    "SELECT * FROM fleet_split WHERE vehicle_id = ? AND log_id = ?", row[:2]
                )
                if found is not None:
                    recorded[(row[0], row[1])] = split_from_row(found)
        return recorded

    def list_split(self, part: SplitPart | str | None = None) -> list[SplitRecord]:
        """Recorded sides, by vehicle and log, optionally of one part."""
        value = None if part is None else enum_value(SplitPart, part, "split part").value
        sql, params = select_sql("fleet_split", {"part": value}, "vehicle_id, log_id")
        with self._tx(write=False) as tx:
            rows = tx.all(sql, params)
        return [split_from_row(r) for r in rows]
