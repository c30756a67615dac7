"""The embedded backend: one SQLite file in WAL mode.

Every write runs under ``BEGIN IMMEDIATE``, which takes the database's single write lock at the
start, so a claim's read-then-update cannot interleave with another process's; other processes
wait up to the busy timeout for the lock. WAL mode lets readers go on while one writes.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

from shared.catalog.backend import Backend, Row, Tx
from shared.catalog.dialect import SQLITE
from shared.catalog.errors import CatalogUnavailableError
from shared.retry import RetryPolicy

BUSY_TIMEOUT_S: Final = 30.0
"""How long a statement waits for another process's write lock before giving up."""
_WAL_RETRY_S: Final = 0.02
"""The delay between tries of the switch to WAL (jittered by half: 10 to 20 ms)."""

# Error codes that mean "cannot use the database now", not "the SQL is wrong".
_UNAVAILABLE: Final = ("SQLITE_BUSY", "SQLITE_LOCKED", "SQLITE_CANTOPEN", "SQLITE_IOERR",
                       "SQLITE_FULL", "SQLITE_READONLY", "SQLITE_NOTADB", "SQLITE_CORRUPT",
                       "SQLITE_PERM", "SQLITE_PROTOCOL")  # fmt: skip


def _dict_row(cursor: sqlite3.Cursor, row: tuple[Any, ...]) -> Row:
    return {column[0]: value for column, value in zip(cursor.description, row, strict=True)}


def _unavailable(err: sqlite3.Error) -> bool:
    name = getattr(err, "sqlite_errorname", "")
    return isinstance(err, sqlite3.OperationalError) and name.startswith(_UNAVAILABLE)


class _SqliteTx(Tx):
    def __init__(self, connection: sqlite3.Connection) -> None:
        self._connection = connection

    def execute(self, sql: str, params: Sequence[Any] = ()) -> int:
        return self._connection.execute(sql, tuple(params)).rowcount

    def one(self, sql: str, params: Sequence[Any] = ()) -> Row | None:
        row: Row | None = self._connection.execute(sql, tuple(params)).fetchone()
        return row

    def all(self, sql: str, params: Sequence[Any] = ()) -> list[Row]:
        return self._connection.execute(sql, tuple(params)).fetchall()


class SqliteBackend(Backend):
    """A catalog in one SQLite file (or ``:memory:``), shared by threads under a lock."""

    dialect = SQLITE

    def __init__(self, path: str, url: str, busy_timeout_s: float = BUSY_TIMEOUT_S) -> None:
        """Open (creating if needed) the database at ``path``; ``url`` names it in messages."""
        self.url = url
        self._lock = threading.Lock()
        try:
            if path != ":memory:":
                Path(path).parent.mkdir(parents=True, exist_ok=True)
            # Autocommit mode: this class issues BEGIN/COMMIT itself.
            connection = sqlite3.connect(
                path, timeout=busy_timeout_s, isolation_level=None, check_same_thread=False
            )
        except (OSError, sqlite3.Error) as err:
            raise CatalogUnavailableError(f"cannot open catalog {url}: {err}") from err
        connection.row_factory = _dict_row
        try:
            connection.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            connection.execute("PRAGMA foreign_keys = ON")
            if path != ":memory:":
                _enable_wal(connection, busy_timeout_s)
        except sqlite3.Error as err:
            connection.close()
            raise CatalogUnavailableError(f"cannot open catalog {url}: {err}") from err
        self._connection: sqlite3.Connection | None = connection

    @contextmanager
    def transaction(self, write: bool = True) -> Iterator[Tx]:
        with self._lock:
            if self._connection is None:
                raise CatalogUnavailableError(f"catalog {self.url} is closed")
            connection = self._connection
            try:
                connection.execute("BEGIN IMMEDIATE" if write else "BEGIN")
                try:
                    yield _SqliteTx(connection)
                except BaseException:
                    connection.execute("ROLLBACK")
                    raise
                connection.execute("COMMIT")
            except sqlite3.Error as err:
                if connection.in_transaction:
                    connection.execute("ROLLBACK")
                if _unavailable(err):
                    raise CatalogUnavailableError(f"catalog {self.url}: {err}") from err
                raise

    def close(self) -> None:
        with self._lock:
            if self._connection is not None:
                self._connection.close()
                self._connection = None


def _enable_wal(connection: sqlite3.Connection, timeout_s: float) -> None:
    """Switch the file to WAL, retrying while another connection holds it: the switch needs the
    file to itself and SQLite answers "locked" at once instead of waiting its busy timeout
    (six processes opening a new catalog together, one of them migrating it)."""
    policy = RetryPolicy(
        initial_s=_WAL_RETRY_S,
        multiplier=1.0,
        max_delay_s=_WAL_RETRY_S,
        max_time_s=max(timeout_s, _WAL_RETRY_S),  # a policy needs a positive deadline
    )
    policy.call(
        lambda: connection.execute("PRAGMA journal_mode = WAL"),
        retry_on=(sqlite3.OperationalError,),
        retry_if=lambda err: "locked" in str(err) or "busy" in str(err),
    )
