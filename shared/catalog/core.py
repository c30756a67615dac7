"""What every part of the catalog shares: the backend, the clock, and value checks."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

from shared.catalog.backend import Backend, Tx
from shared.catalog.errors import CatalogInputError

Clock = Callable[[], float]
E = TypeVar("E")
S = TypeVar("S", bound=StrEnum)


class CatalogCore:
    """The backend, clock and defaults that the table mixins of :class:`Catalog` build on."""

    def __init__(
        self,
        backend: Backend,
        *,
        clock: Clock = time.time,
        lease_s: float = 300.0,
        max_attempts: int = 3,
    ) -> None:
        """Use ``backend`` (already migrated); ``clock`` gives epoch seconds for every stamp."""
        self.backend = backend
        self.clock = clock
        self.lease_s = positive(lease_s, "lease_s")
        self.max_attempts = at_least(max_attempts, 1, "max_attempts")

    def ping(self) -> None:
        """Raise unless the catalog answers a read. For SQLite also unless its file is still
        there: an open connection keeps reading a file deleted under it, while every other
        process would see a new, empty catalog."""
        with self.backend.transaction(write=False) as tx:
            if self.backend.dialect.name != "sqlite":
                tx.one("SELECT 1 AS one")
                return
            for row in tx.all("PRAGMA database_list"):
                name = str(row.get("file") or "")
                if row.get("name") == "main" and name and not Path(name).exists():
                    raise FileNotFoundError(f"catalog file {name} is gone")

    @property
    def url(self) -> str:
        """The catalog's URL with the password masked."""
        return self.backend.url

    def _tx(self, write: bool = True) -> AbstractContextManager[Tx]:
        return self.backend.transaction(write)

    def _now(self, now: float | None = None) -> float:
        return float(self.clock() if now is None else now)

    def close(self) -> None:
        """Close the database connection."""
        self.backend.close()

    def __enter__(self: E) -> E:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def dump_json(value: Mapping[str, Any] | list[Any] | None, what: str) -> str:
    """``value`` as canonical JSON text, or CatalogInputError naming the field ``what``."""
    try:
        return json.dumps(value if value is not None else {}, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise CatalogInputError(f"{what} must be JSON-serialisable without NaN: {err}") from err


def load_json(text: str | None) -> Any:
    """The value of a JSON column (None stays None)."""
    return None if text is None else json.loads(text)


def positive(value: float, what: str) -> float:
    """A finite number above zero."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise CatalogInputError(f"{what} must be a number above 0, got {value!r}")
    if not math.isfinite(value):
        raise CatalogInputError(f"{what} must be finite, got {value!r}")
    return float(value)


def at_least(value: int, low: int, what: str) -> int:
    """An int no smaller than ``low``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise CatalogInputError(f"{what} must be an integer >= {low}, got {value!r}")
    return value


def text(value: str, what: str, max_len: int = 1024) -> str:
    """A non-empty string without control characters, at most ``max_len`` long."""
    if not isinstance(value, str) or not value or len(value) > max_len:
        raise CatalogInputError(f"{what} must be a string of 1 to {max_len} characters")
    if any(ord(c) < 32 for c in value):
        raise CatalogInputError(f"{what} must not contain control characters: {value!r}")
    return value


def enum_value(enum: type[S], value: Any, what: str) -> S:
    """``value`` as a member of ``enum``, or CatalogInputError listing the allowed names."""
    try:
        return enum(value)
    except ValueError as err:
        allowed = ", ".join(m.value for m in enum)
        raise CatalogInputError(f"unknown {what} {value!r}: use one of {allowed}") from err


def select_sql(
    table: str, filters: Mapping[str, Any], order: str, limit: int | None = None
) -> tuple[str, list[Any]]:
    """``SELECT *`` from ``table`` where each non-None filter column equals its value."""
    used = {column: value for column, value in filters.items() if value is not None}
    sql = f"SELECT * FROM {table}"
    if used:
        sql += " WHERE " + " AND ".join(f"{column} = ?" for column in used)
    sql += f" ORDER BY {order}"
    params = list(used.values())
    if limit is not None:
        sql += " LIMIT ?"
        params.append(at_least(limit, 0, "limit"))
    return sql, params
