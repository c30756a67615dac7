"""Replay protection: a time window and a persistent set of seen nonces.

A request is fresh when its ``ts_ns`` (int64 nanoseconds, range-checked before any arithmetic)
is within ``window_s`` of the server clock and its ``(vehicle, nonce)`` pair has not been seen.
The refusal says how far ahead of (``+``) or behind (``-``) the server clock it was. Seen
nonces are kept in a small SQLite file, so a replay is refused across a server restart too;
entries older than the window are pruned (their requests would be refused by the time check
anyway).
"""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Final, Self

from shared.errors import UnavailableError
from shared.protocol.errors import ProtocolInputError, ReplayError

DEFAULT_WINDOW_S: Final = 300.0
#: Largest timestamp a request may carry: int64 nanoseconds (what SQLite and the logs store).
MAX_TS_NS: Final = 2**63 - 1
_PRUNE_EVERY: Final = 1000

_SCHEMA = """
CREATE TABLE IF NOT EXISTS seen_nonces (
    vehicle TEXT NOT NULL,
    nonce TEXT NOT NULL,
    ts_ns INTEGER NOT NULL,
    PRIMARY KEY (vehicle, nonce)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS seen_nonces_ts ON seen_nonces (ts_ns);
"""


class ReplayGuard:
    """Refuses stale and repeated requests; safe to share between threads."""

    def __init__(
        self,
        path: Path | str,
        window_s: float = DEFAULT_WINDOW_S,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.path = Path(path)
        self.window_ns = int(window_s * 1e9)
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self._since_prune = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            # NORMAL: a process crash loses nothing (the WAL is in the OS); only power loss may.
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)
        except sqlite3.Error as err:
            raise UnavailableError(f"cannot open the replay guard {self.path}: {err}") from err

    def check(self, vehicle: str, nonce: str, ts_ns: int) -> None:
        """Record the request, or raise :class:`ReplayError` if it is stale or seen before."""
        if isinstance(ts_ns, bool) or not isinstance(ts_ns, int) or not 0 <= ts_ns <= MAX_TS_NS:
            raise ProtocolInputError(
                f"request of vehicle {vehicle!r}: ts_ns must be an integer in 0..{MAX_TS_NS} "
                "(int64 nanoseconds since the epoch)"
            )
        now = self._clock_ns()
        ahead_ns = ts_ns - now  # > 0: stamped in the server's future
        if abs(ahead_ns) > self.window_ns:
            raise ReplayError(
                f"request of vehicle {vehicle!r} is {ahead_ns / 1e9:+.1f}s "
                f"{'ahead of' if ahead_ns > 0 else 'behind'} the server clock, outside the "
                f"replay window of {self.window_ns / 1e9:g}s (check the vehicle's clock)"
            )
        with self._lock:
            try:
                cursor = self._db.execute(
                    "INSERT OR IGNORE INTO seen_nonces (vehicle, nonce, ts_ns) VALUES (?, ?, ?)",
                    (vehicle, nonce, ts_ns),
                )
                if cursor.rowcount == 0:
                    raise ReplayError(
                        f"replayed request: nonce {nonce} of vehicle {vehicle!r} was already used"
                    )
                self._since_prune += 1
                if self._since_prune >= _PRUNE_EVERY:
                    self._prune(now)
            except sqlite3.Error as err:
                raise UnavailableError(f"replay guard {self.path}: {err}") from err

    def _prune(self, now_ns: int) -> None:
        # Keep twice the window: a request may be stamped up to one window in the future.
        self._db.execute("DELETE FROM seen_nonces WHERE ts_ns < ?", (now_ns - 2 * self.window_ns,))
        self._since_prune = 0

    def prune(self) -> None:
        """Forget nonces too old to matter."""
        with self._lock:
            self._prune(self._clock_ns())

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
