"""Commit attempts per upload that failed for no reason of their own: how a poison log is caught.

A log whose commit raises an unexpected (``internal``) error every time, or kills the process
(a memory bomb), would be retried by its vehicle forever. So each commit of an upload is counted
*before* it runs and forgiven when it ends in an answer (committed, quarantined, refused) or in a
transient failure (the store or catalog unavailable, an ``OSError`` of the host); what is left
counts the commits that failed internally or never finished. Once ``ingest.max_commit_attempts``
such commits have happened, the next commit quarantines the log unread, with the last failure's
exception class as its reason (see :meth:`ingest.service.IngestService.commit`); should even
that fail as many times again, the upload's chunks are dropped and the commit refused for good
(:class:`PoisonUploadError`), so the vehicle stops and keeps its copy.

The counts live in a small SQLite file in the staging directory (``.commit_attempts.sqlite``), so
they survive the crash they are counting; an upload's row goes when its commit is done or its
chunks are dropped.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from ingest.errors import IngestError
from shared.errors import RefusedError, UnavailableError

#: The reason recorded while a commit runs: still there after a crash.
UNFINISHED: Final = "unfinished"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS commit_attempts (
    vehicle TEXT NOT NULL,
    log TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    failures INTEGER NOT NULL,
    last_error TEXT NOT NULL,
    updated_s REAL NOT NULL,
    PRIMARY KEY (vehicle, log, sha256)
) WITHOUT ROWID;
"""


class PoisonUploadError(IngestError, RefusedError):
    """Commits of an upload failed so often, quarantining it included, that its chunks were
    dropped; the vehicle must not send it again."""


@dataclass(frozen=True)
class Attempts:
    """What went wrong before with one upload's commits."""

    failures: int = 0
    last_error: str = ""


class CommitAttempts:
    """Counts failed commits per upload (vehicle, log, sha256); safe to share between threads."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")  # a process crash loses nothing
            self._db.executescript(_SCHEMA)
        except sqlite3.Error as err:
            raise UnavailableError(f"cannot open the commit attempts {self.path}: {err}") from err

    def _execute(self, sql: str, args: tuple[object, ...]) -> list[tuple[object, ...]]:
        with self._lock:
            try:
                return self._db.execute(sql, args).fetchall()
            except sqlite3.Error as err:
                raise UnavailableError(f"commit attempts {self.path}: {err}") from err

    def get(self, vehicle: str, log: str, sha256: str) -> Attempts:
        """The failures counted so far (an unfinished commit counts as one)."""
        rows = self._execute(
            "SELECT failures, last_error FROM commit_attempts "
            "WHERE vehicle = ? AND log = ? AND sha256 = ?",
            (vehicle, log, sha256),
        )
        if not rows:
            return Attempts()
        failures, last_error = rows[0]
        return Attempts(int(str(failures)), str(last_error))

    def begin(self, vehicle: str, log: str, sha256: str) -> Attempts:
        """Count a commit about to run as failed until :meth:`forgive` says otherwise.

        Returns:
            What was counted before this one.
        """
        before = self.get(vehicle, log, sha256)
        self._execute(
            "INSERT INTO commit_attempts VALUES (?, ?, ?, 1, ?, ?) "
            "ON CONFLICT (vehicle, log, sha256) DO UPDATE SET failures = failures + 1, "
            "last_error = excluded.last_error, updated_s = excluded.updated_s",
            (vehicle, log, sha256, UNFINISHED, time.time()),
        )
        return before

    def failed(self, vehicle: str, log: str, sha256: str, error: str) -> None:
        """Name the error of the commit that :meth:`begin` counted."""
        self._execute(
            "UPDATE commit_attempts SET last_error = ? "
            "WHERE vehicle = ? AND log = ? AND sha256 = ?",
            (error, vehicle, log, sha256),
        )

    def forgive(self, vehicle: str, log: str, sha256: str, previous: Attempts) -> None:
        """Undo :meth:`begin`'s count: the commit failed for a transient reason."""
        if previous.failures == 0:
            self.clear(vehicle, log, sha256)
            return
        self._execute(
            "UPDATE commit_attempts SET failures = ?, last_error = ? "
            "WHERE vehicle = ? AND log = ? AND sha256 = ?",
            (previous.failures, previous.last_error, vehicle, log, sha256),
        )

    def clear(self, vehicle: str, log: str, sha256: str) -> None:
        """Forget the upload (its commit is done, or its chunks were dropped)."""
        self._execute(
            "DELETE FROM commit_attempts WHERE vehicle = ? AND log = ? AND sha256 = ?",
            (vehicle, log, sha256),
        )

    def prune(self, older_than_s: float, now_s: float | None = None) -> int:
        """Forget uploads untouched this long (abandoned); how many were forgotten."""
        cutoff = (time.time() if now_s is None else now_s) - older_than_s
        with self._lock:
            try:
                cursor = self._db.execute(
                    "DELETE FROM commit_attempts WHERE updated_s < ?", (cutoff,)
                )
            except sqlite3.Error as err:
                raise UnavailableError(f"commit attempts {self.path}: {err}") from err
            return cursor.rowcount

    def close(self) -> None:
        with self._lock:
            self._db.close()
