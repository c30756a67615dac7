"""Federated rounds and the vehicles' weight updates to them.

A round is ``open`` while it takes updates (one per vehicle; sending the same one again is a
no-op), ``aggregated`` once the trainer has combined them, and ``closed`` at the end (an open
round may be closed directly when it is abandoned). Closing a closed round changes nothing. A
model has at most one ``open`` round at a time (:meth:`FedRounds.open_round`).
"""

from __future__ import annotations

import uuid
from collections.abc import Mapping
from typing import Any, Final

from shared.catalog.backend import Row, Tx
from shared.catalog.core import (
    CatalogCore,
    at_least,
    dump_json,
    enum_value,
    load_json,
    select_sql,
    text,
)
from shared.catalog.dialect import insert_sql
from shared.catalog.errors import (
    CatalogNotFoundError,
    IllegalTransitionError,
    RoundBusyError,
    RoundConflictError,
    UpdateConflictError,
)
from shared.catalog.records import FedRound, FedUpdate, RoundState
from shared.ids import validate_id, validate_sha256

_ROUND_COLUMNS: Final = ("round_id", "model_name", "base_version", "state", "created_at",
                         "summary")  # fmt: skip
_UPDATE_COLUMNS: Final = ("round_id", "vehicle_id", "object_key", "sha256", "n_samples",
                          "created_at")  # fmt: skip


def round_from_row(row: Row) -> FedRound:
    """A :class:`FedRound` from its table row."""
    closed_at = row["closed_at"]
    return FedRound(
        round_id=row["round_id"],
        model_name=row["model_name"],
        base_version=row["base_version"],
        state=RoundState(row["state"]),
        created_at=float(row["created_at"]),
        closed_at=None if closed_at is None else float(closed_at),
        summary=load_json(row["summary"]),
    )


def update_from_row(row: Row) -> FedUpdate:
    """A :class:`FedUpdate` from its table row."""
    return FedUpdate(
        round_id=row["round_id"],
        vehicle_id=row["vehicle_id"],
        object_key=row["object_key"],
        sha256=row["sha256"],
        n_samples=int(row["n_samples"]),
        created_at=float(row["created_at"]),
    )


class FedRounds(CatalogCore):
    """The ``fed_rounds`` and ``fed_updates`` tables."""

    def open_round(
        self,
        model_name: str,
        base_version: str,
        round_id: str | None = None,
        summary: Mapping[str, Any] | None = None,
    ) -> FedRound:
        """Open a round on a registered base model; ``round_id`` defaults to a random hex id.

        ``summary`` is the round's summary from the start (the trainer keeps the signed round
        spec there, so a round is never open without it). Opening an existing ``round_id`` again
        for the same model and base returns it as it is (its summary unchanged). A model has at
        most one open round: the check and the insert are one transaction that holds the
        model's rows (``FOR UPDATE`` on PostgreSQL, SQLite's write lock), and a partial unique
        index (migration 3) refuses a second open round whatever writes it.

        Raises:
            CatalogNotFoundError: the base model version is not registered.
            RoundConflictError: the round id exists for another model or base version.
            RoundBusyError: another round of the model is open.
        """
        rid = validate_id(round_id if round_id is not None else uuid.uuid4().hex, "round id")
        start = dump_json(dict(summary or {}), f"round {rid} summary")
        values = (rid, model_name, base_version, RoundState.OPEN.value, self._now(), start)
        with self._tx() as tx:
            # Every version of the model, locked: concurrent opens of the model are ordered.
            versions = tx.all(
                f"SELECT version FROM models WHERE name = ?{self.backend.dialect.for_update}",
                (model_name,),
            )
            if base_version not in {r["version"] for r in versions}:
                raise CatalogNotFoundError(
                    f"cannot open round {rid}: no model {model_name} {base_version} "
                    f"in catalog {self.url}"
                )
            row = self._round(tx, rid)
            if row is None:
                busy = tx.one(
                    "SELECT round_id, created_at FROM fed_rounds "
                    "WHERE model_name = ? AND state = 'open'",
                    (model_name,),
                )
                if busy is not None:
                    raise RoundBusyError(
                        f"cannot open round {rid}: round {busy['round_id']} of model "
                        f"{model_name} is open (one open round per model) in catalog {self.url}"
                    )
                tx.execute(insert_sql("fed_rounds", _ROUND_COLUMNS, conflict=("round_id",)), values)
                row = self._round(tx, rid)
        found = self._round_found(row, rid)
        if (found.model_name, found.base_version) != (model_name, base_version):
            raise RoundConflictError(
                f"round {rid} already exists for model {found.model_name} {found.base_version}"
            )
        return found

    def get_round(self, round_id: str) -> FedRound | None:
        """The round, or None."""
        with self._tx(write=False) as tx:
            row = self._round(tx, round_id)
        return None if row is None else round_from_row(row)

    def list_rounds(
        self, model_name: str | None = None, state: RoundState | str | None = None
    ) -> list[FedRound]:
        """Rounds, oldest first, optionally of one model and/or in one state."""
        value = None if state is None else enum_value(RoundState, state, "round state").value
        sql, params = select_sql(
            "fed_rounds", {"model_name": model_name, "state": value}, "created_at, round_id"
        )
        with self._tx(write=False) as tx:
            rows = tx.all(sql, params)
        return [round_from_row(r) for r in rows]

    def add_update(
        self, round_id: str, vehicle_id: str, object_key: str, sha256: str, n_samples: int
    ) -> bool:
        """Add a vehicle's update to an open round; False if that same update is there already.

        Raises:
            IllegalTransitionError: the round is no longer open.
            UpdateConflictError: the vehicle sent a different update to this round.
        """
        where = f"update of {vehicle_id} to round {round_id}"
        values = (
            round_id, vehicle_id, text(object_key, f"{where}: object_key"),
            validate_sha256(sha256), at_least(n_samples, 1, f"{where}: n_samples"), self._now(),
        )  # fmt: skip
        with self._tx() as tx:
            fed_round = self._round(tx, round_id, lock=True)
            if fed_round is None:
                raise CatalogNotFoundError(f"no round {round_id} in catalog {self.url}")
            if fed_round["state"] != RoundState.OPEN:
                raise IllegalTransitionError(
                    f"round {round_id} is {fed_round['state']}; it takes updates only while open"
                )
            if tx.one("SELECT 1 AS x FROM vehicles WHERE vehicle_id = ?", (vehicle_id,)) is None:
                raise CatalogNotFoundError(f"{where}: no vehicle {vehicle_id!r} in the catalog")
            insert = insert_sql("fed_updates", _UPDATE_COLUMNS, conflict=("round_id", "vehicle_id"))
            if tx.execute(insert, values):
                return True
            row = tx.one(
                "SELECT sha256 FROM fed_updates WHERE round_id = ? AND vehicle_id = ?",
                (round_id, vehicle_id),
            )
        if row is None or row["sha256"] != sha256:
            theirs = row["sha256"] if row else "?"
            raise UpdateConflictError(f"{where}: already sent with sha256 {theirs}, not {sha256}")
        return False

    def list_updates(self, round_id: str) -> list[FedUpdate]:
        """The round's updates, by vehicle."""
        with self._tx(write=False) as tx:
            rows = tx.all(
                "SELECT * FROM fed_updates WHERE round_id = ? ORDER BY vehicle_id", (round_id,)
            )
        return [update_from_row(r) for r in rows]

    def aggregate_round(self, round_id: str, summary: Mapping[str, Any] | None = None) -> FedRound:
        """Mark an open round aggregated, recording the aggregation's ``summary``."""
        return self._move(round_id, RoundState.AGGREGATED, {RoundState.OPEN}, summary)

    def close_round(self, round_id: str, summary: Mapping[str, Any] | None = None) -> FedRound:
        """Close an open or aggregated round, merging ``summary`` into the round's."""
        return self._move(
            round_id, RoundState.CLOSED, {RoundState.OPEN, RoundState.AGGREGATED}, summary
        )

    def _move(
        self,
        round_id: str,
        new: RoundState,
        allowed_from: set[RoundState],
        summary: Mapping[str, Any] | None,
    ) -> FedRound:
        now = self._now()
        with self._tx() as tx:
            row = self._round(tx, round_id, lock=True)
            if row is None:
                raise CatalogNotFoundError(f"no round {round_id} in catalog {self.url}")
            old = RoundState(row["state"])
            if old != new:
                if old not in allowed_from:
                    raise IllegalTransitionError(
                        f"round {round_id} is {old.value}; it cannot become {new.value}"
                    )
                merged = {**load_json(row["summary"]), **(summary or {})}
                closed_at = now if new == RoundState.CLOSED else None
                tx.execute(
                    "UPDATE fed_rounds SET state = ?, summary = ?, closed_at = ? "
                    "WHERE round_id = ?",
                    (
                        new.value,
                        dump_json(merged, f"round {round_id} summary"),
                        closed_at,
                        round_id,
                    ),
                )
                row = self._round(tx, round_id)
        return self._round_found(row, round_id)

    def _round_found(self, row: Row | None, round_id: str) -> FedRound:
        if row is None:  # pragma: no cover - written or locked in the same transaction
            raise CatalogNotFoundError(f"no round {round_id} in catalog {self.url}")
        return round_from_row(row)

    def _round(self, tx: Tx, round_id: str, lock: bool = False) -> Row | None:
        suffix = self.backend.dialect.for_update if lock else ""
        return tx.one(f"SELECT * FROM fed_rounds WHERE round_id = ?{suffix}", (round_id,))
