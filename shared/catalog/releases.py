"""The release log: per model, signed release records numbered 1, 2, 3, ... (never reused).

The catalog is the source of truth for a model's release sequence. :meth:`ReleaseLog.issue_release`
takes the next number under the same row locks as a promotion (every version of the name,
``FOR UPDATE`` on PostgreSQL, SQLite's write lock), asks the caller to build and sign the record
for that number, and stores it in the same transaction; so two concurrent issuers get two
different numbers, and a crash stores either the whole record or nothing. The catalog does not
read the record: the trainer signs it and the model server hands it out unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from shared.catalog.backend import Row
from shared.catalog.core import CatalogCore, dump_json, load_json
from shared.catalog.errors import CatalogInputError, CatalogNotFoundError, IllegalTransitionError
from shared.catalog.records import ModelState, ReleaseRecord

#: Builds the signed record for ``(sequence, issued_at epoch seconds)``.
RecordMaker = Callable[[int, float], Mapping[str, Any]]


def release_from_row(row: Row) -> ReleaseRecord:
    """A :class:`ReleaseRecord` from its table row."""
    return ReleaseRecord(
        name=row["name"],
        sequence=int(row["seq"]),
        version=row["version"],
        record=load_json(row["record"]),
        issued_at=float(row["issued_at"]),
    )


class ReleaseLog(CatalogCore):
    """The ``model_releases`` table."""

    def issue_release(self, name: str, version: str, make: RecordMaker) -> ReleaseRecord:
        """Store the next release of ``name``, naming ``version`` (which must be promoted).

        ``make(sequence, issued_at)`` returns the signed record, a JSON object whose
        ``sequence`` and ``version`` fields must be the ones given (checked before storing).

        Raises:
            CatalogNotFoundError: no such version.
            IllegalTransitionError: the version is not promoted (nothing would serve it).
        """
        now = self._now()
        with self._tx() as tx:
            rows = tx.all(
                f"SELECT version, state FROM models WHERE name = ?"
                f"{self.backend.dialect.for_update}",
                (name,),
            )
            state = next((r["state"] for r in rows if r["version"] == version), None)
            if state is None:
                raise CatalogNotFoundError(f"no model {name} {version} in catalog {self.url}")
            if state != ModelState.PROMOTED:
                raise IllegalTransitionError(
                    f"model {name} {version} is {state}: only a promoted version is released"
                )
            top = tx.one("SELECT MAX(seq) AS seq FROM model_releases WHERE name = ?", (name,))
            sequence = 1 + (int(top["seq"]) if top and top["seq"] is not None else 0)
            record = make(sequence, now)
            if record.get("sequence") != sequence or record.get("version") != version:
                raise CatalogInputError(
                    f"release record of {name} must carry sequence {sequence} and version "
                    f"{version}, not {record.get('sequence')!r} and {record.get('version')!r}"
                )
            tx.execute(
                "INSERT INTO model_releases (name, seq, version, record, issued_at) "
                "VALUES (?, ?, ?, ?, ?)",
                (name, sequence, version, dump_json(record, "release record"), now),
            )
        return ReleaseRecord(name, sequence, version, dict(record), now)

    def latest_release(self, name: str) -> ReleaseRecord | None:
        """The release of ``name`` with the highest sequence, or None."""
        with self._tx(write=False) as tx:
            row = tx.one(
                "SELECT * FROM model_releases WHERE name = ? ORDER BY seq DESC LIMIT 1", (name,)
            )
        return None if row is None else release_from_row(row)

    def list_releases(self, name: str) -> list[ReleaseRecord]:
        """Every release of ``name``, lowest sequence first."""
        with self._tx(write=False) as tx:
            rows = tx.all("SELECT * FROM model_releases WHERE name = ? ORDER BY seq", (name,))
        return [release_from_row(r) for r in rows]
