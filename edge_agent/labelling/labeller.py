"""The vehicle labels its own closed logs: one log per :meth:`SpoolLabeller.step`.

The work is :func:`supervision.label_drive`, the labeler worker's own function, on
``ready/<log>.mcap``, with ``[edge.labelling]``'s supervision settings and odometer. A step:

1. does nothing while a segment is being recorded (``recording``), unless
   ``while_recording``; nothing while another labeller holds the spool's labelling lock;
2. takes the oldest log to label: no record, ``pending``, a ``labelling`` record a crash left
   (that run counts as an attempt: ``max_attempts`` of them fail the log), or a shard made
   with other settings;
3. writes its ``labelling`` record, labels with OpenCV's and torch's threads bounded to
   ``threads``, checking before each stage whether to give up (a stop, or recording started:
   the log goes back to ``pending`` and the attempt is not counted);
4. writes the shard atomically, then under the spool's lock the ``labelled`` record if the log
   is still there (else it deletes the shard: the deleter took the log meanwhile).

The thread that steps it calls :meth:`SpoolLabeller.lower_priority` first (the agent's
``labelling`` daemon and ``visc edge label`` do), which adds ``nice`` to that thread only.

A log that cannot be labelled (an ``InvalidInputError``: no radar, unreadable, no trajectory)
fails at once with its reason; any other error leaves it ``pending`` with the reason until its
``max_attempts``-th try, then ``failed``. Failed logs are never retried on their own.
"""

from __future__ import annotations

import fcntl
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from typing import Any, Literal

from edge_agent.errors import EdgeError, SpoolError, StoppedError
from edge_agent.labelling.records import (
    LogLabels,
    LogLabelState,
    spool_labels,
    write_label_state,
)
from edge_agent.priority import lower_thread_priority
from edge_agent.settings import EdgeLabellingSettings
from edge_agent.spool import Spool
from shared.errors import InvalidInputError
from shared.ids import sha256_file
from shared.labels import write_shard
from supervision import label_drive, shard_quality
from supervision.config import LABELER_VERSION

#: ``rejected``: the log failed for good; ``deferred``: it failed, and is tried again later.
Outcome = Literal["labelled", "rejected", "deferred", "idle", "recording", "busy", "stopped"]
LOCK_NAME = ".labelling.lock"


class RecordingStartedError(EdgeError):
    """Labelling given up because a segment started recording (``while_recording`` is off)."""


@dataclass(frozen=True)
class LabellingResult:
    """What one step did, to which log, and why (a failure's or a give-up's reason)."""

    outcome: Outcome
    log: str | None = None
    n_pairs: int = 0
    seconds: float = 0.0
    detail: str = ""


class SpoolLabeller:
    """Labels the spool's closed logs, one per step (see the module's docstring)."""

    def __init__(
        self,
        spool: Spool,
        settings: EdgeLabellingSettings | None = None,
        *,
        recording: Callable[[], bool] | None = None,
        stop: threading.Event | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        """``recording()`` says whether a segment is being recorded (default: one is open in
        the spool's ``recording/``)."""
        self.spool = spool
        self.settings = settings or EdgeLabellingSettings()
        self.recording = recording or (lambda: spool.open_segment() is not None)
        self.stop = stop or threading.Event()
        self.clock_ns = clock_ns
        self.config_hash = self.settings.supervision.config_hash()
        self._odometer: Any = None
        self._odometer_loaded = False
        self._niced: set[int] = set()

    # --- choosing -----------------------------------------------------------------------------
    def wanted(self, item: LogLabels) -> bool:
        """Whether ``item``'s log is one to label now."""
        record = item.record
        status = item.status
        if status == "pending" or record is None:
            return True
        if status == "labelled":
            return (record.labeler_version, record.config_hash) != (
                LABELER_VERSION,
                self.config_hash,
            ) or not self.spool.label_shard_path(record.log).is_file()
        return status == "labelling"  # a crash left it: from the start again

    def next_log(self) -> LogLabels | None:
        """The oldest log to label, if any."""
        return next((i for i in spool_labels(self.spool) if self.wanted(i)), None)

    # --- one step -----------------------------------------------------------------------------
    def step(self) -> LabellingResult:
        """Label one log, or say why not (see the module's docstring)."""
        if self.stop.is_set():
            return LabellingResult("stopped", detail="the agent is stopping")
        if not self.settings.while_recording and self.recording():
            return LabellingResult("recording", detail="a segment is being recorded")
        with self._locked() as held:
            if not held:
                return LabellingResult("busy", detail="another labeller holds the spool")
            self.spool.drop_orphan_labels()
            item = self.next_log()
            if item is None:
                return LabellingResult("idle")
            return self._label(item)

    def _label(self, item: LogLabels) -> LabellingResult:
        log, previous = item.log.log, item.record
        tried = 0  # runs started on these bytes since they were last labelled
        if previous is not None and previous.log_sha256 == item.log.sha256:
            tried = previous.attempts if item.status in ("pending", "labelling") else 0
        if item.status == "labelling" and tried >= self.settings.max_attempts:
            why = f"crashed {tried} times while labelling (max_attempts)"
            return self._finish(item, "failed", tried, why)
        attempts = tried + 1
        started = self.clock_ns()
        self._record(item, "labelling", attempts, started_ns=started)
        t0 = time.monotonic()
        try:
            with self._bounded_threads():
                shard = label_drive(
                    self.spool.mcap_path(log),
                    self.settings.supervision,
                    odometer=self._load_odometer(),
                    log_id=log,
                    vehicle_id=item.log.vehicle,
                    between=self._check,
                )
        except (StoppedError, RecordingStartedError) as err:
            self._record(item, "pending", attempts - 1, reason=str(err))
            outcome: Outcome = "stopped" if isinstance(err, StoppedError) else "recording"
            return LabellingResult(outcome, log, detail=str(err))
        except Exception as err:  # one bad log never stops the labeller
            reason = f"{type(err).__name__}: {err}"
            final = isinstance(err, InvalidInputError) or attempts >= self.settings.max_attempts
            status: Literal["failed", "pending"] = "failed" if final else "pending"
            return self._finish(item, status, attempts, reason, time.monotonic() - t0)
        path = write_shard(self.spool.label_shard_path(log), shard)
        labelled = self._state(
            item,
            "labelled",
            attempts,
            started_ns=started,
            finished_ns=self.clock_ns(),
            n_pairs=len(shard),
            shard_sha256=sha256_file(path),
            shard_bytes=path.stat().st_size,
            quality=shard_quality(shard),
        )
        with self.spool.locked():
            if not self.spool.mcap_path(log).exists():  # evicted while it was labelled
                self.spool.drop_orphan_labels()
                return LabellingResult("idle", log, detail="the log left the spool meanwhile")
            write_label_state(self.spool, labelled)
        return LabellingResult("labelled", log, len(shard), time.monotonic() - t0)

    def _finish(
        self,
        item: LogLabels,
        status: Literal["failed", "pending"],
        attempts: int,
        reason: str,
        seconds: float = 0.0,
    ) -> LabellingResult:
        if not self.spool.mcap_path(item.log.log).exists():
            self.spool.drop_orphan_labels()
            return LabellingResult("idle", item.log.log, detail="the log left the spool meanwhile")
        self._record(item, status, attempts, reason=reason, finished_ns=self.clock_ns())
        outcome: Outcome = "rejected" if status == "failed" else "deferred"
        return LabellingResult(outcome, item.log.log, seconds=seconds, detail=reason)

    # --- records ------------------------------------------------------------------------------
    def _state(self, item: LogLabels, status: Any, attempts: int, **fields: Any) -> LogLabelState:
        return LogLabelState(
            log=item.log.log,
            log_sha256=item.log.sha256,
            status=status,
            attempts=attempts,
            labeler_version=LABELER_VERSION,
            config_hash=self.config_hash,
            **fields,
        )

    def _record(self, item: LogLabels, status: Any, attempts: int, **fields: Any) -> None:
        write_label_state(self.spool, self._state(item, status, attempts, **fields))

    # --- stops, threads, the lock -------------------------------------------------------------
    def _check(self, stage: str) -> None:
        """Before each stage: give up on a stop, or when recording started."""
        if self.stop.is_set():
            raise StoppedError(f"stopped before {stage}")
        if not self.settings.while_recording and self.recording():
            raise RecordingStartedError(f"recording started before {stage}")

    def lower_priority(self) -> None:
        """Add ``nice`` to the calling thread's niceness, once per thread (Linux: os.nice is
        per thread, so the agent's other daemons keep theirs); the labelling thread calls it."""
        tid = threading.get_native_id()
        if tid in self._niced:
            return
        if lower_thread_priority(self.settings.nice):
            self._niced.add(tid)

    def _load_odometer(self) -> Any:
        if not self._odometer_loaded:
            path = self.settings.odometer
            if path is not None:
                from odometry.odometer import load_odometer

                self._odometer = load_odometer(path)
            self._odometer_loaded = True
        return self._odometer

    @contextmanager
    def _bounded_threads(self) -> Iterator[None]:
        """OpenCV's (and, when loaded, torch's) threads at most ``threads`` meanwhile."""
        import cv2

        before = cv2.getNumThreads()
        if before > self.settings.threads:
            cv2.setNumThreads(self.settings.threads)
        try:
            if "torch" in sys.modules:  # an odometer runs on torch; never import it otherwise
                from edge_agent.local_training import limited_threads

                with limited_threads(self.settings.threads):
                    yield
            else:
                yield
        finally:
            cv2.setNumThreads(before)

    @contextmanager
    def _locked(self) -> Iterator[bool]:
        """The spool's labelling lock (one labeller per spool, across processes), if free."""
        self.spool.labels.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(self.spool.labels / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise SpoolError(f"{self.spool.labels}: cannot open the labelling lock: {err}") from err
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                yield False
                return
            try:
                yield True
            finally:
                with suppress(OSError):
                    fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)
