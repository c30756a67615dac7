"""The running service's sweep of abandoned uploads: one pass every ``sweep_interval_s``.

An upload no chunk arrived for in ``abandoned_after_s`` is dropped
(:meth:`~ingest.staging.Staging.sweep_abandoned`), which frees its share of the staging quotas;
uploads a chunk or a commit is at work on are left alone. The vehicle that abandoned it loses
nothing: its log stays in its spool until committed, and a later status answers ``unknown``, so
it starts that upload again. One pass is a walk of the staging directory (a few stat calls per
open upload, and the quotas bound how many there are).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from ingest.staging_area import StagingArea
from shared.observability import event

logger = logging.getLogger("visc.ingest.sweeper")


class Sweeper:
    """Sweeps a staging directory's abandoned uploads in a thread, every ``every_s`` seconds."""

    def __init__(
        self,
        staging: StagingArea,
        idle_s: float,
        every_s: float,
        on_swept: Callable[[int], None] | None = None,
    ) -> None:
        """Drop uploads idle for ``idle_s``; ``on_swept`` is told how many each pass dropped."""
        self.staging = staging
        self.idle_s = idle_s
        self.every_s = every_s
        self.passes = 0
        self._on_swept = on_swept
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sweep(self) -> int:
        """One pass; how many uploads it dropped."""
        dropped = self.staging.sweep_abandoned(self.idle_s)
        self.passes += 1
        if dropped:
            if self._on_swept is not None:
                self._on_swept(dropped)
            event(logger, "staging_swept", dropped=dropped, idle_s=self.idle_s)
        return dropped

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                self.sweep()
            except Exception:  # a bad pass is logged; the next one runs on time
                logger.exception("staging_sweep_failed")

    def start(self) -> None:
        """Sweep every ``every_s`` from now on, until :meth:`close`."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="staging-sweeper", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop sweeping (waits for a pass in progress); idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join()
