"""The uploader: sends spooled logs to the ingest service, one log per :meth:`Uploader.step`.

A step takes the first log of the queue (pinned first, then higher ``priority``, then oldest;
with ``order="uncertainty"`` the highest upload score of :mod:`edge_agent.uncertainty` comes
before age, and logs without a score follow the scored ones, oldest first),
asks the server's status (the truth about which chunks it holds, so a restart after kill -9
resends only what never arrived), sends the missing chunks with up to ``in_flight`` requests
outstanding, and commits. Congestion control blocks rather than drops: when the window is
full the step waits for an ack; a timeout halves the window (down to 1), each ack grows it by
``1/window`` (up to ``in_flight``), and the failed step ends so the loop backs off. A token
bucket caps the bandwidth. Acks are written to the log's sidecar (its progress) at most every
``progress_s`` and when the sending ends, not once per chunk (each write is a temp file, two
fsyncs and a rename: ~0.5 ms of CPU, ~1 ms in the loop's thread); the sidecar's ``acked`` is
progress to show, never what a restart trusts: that is the server's status.

A log the server refuses for good becomes ``rejected``, with the refusal as its reason, and is
never sent again on its own (``visc edge requeue`` does; the deleter may evict it by its rules):
the ingest says in each (signed) error reply whether the same request may succeed later
(:mod:`ingest.replies`): a log over the size limit, a log id taken by other content, chunks
that do not make the log are not; the store or catalog down, an upload not complete yet, a
corrupted chunk or an unexpected error are, and are retried after the loop's backoff (a log
whose commit keeps failing is quarantined by the ingest itself). A server that does not say is
taken at its error code (``invalid`` is for good). A log whose file cannot be read is set aside
under ``broken/``; none of these stops the uploader.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Literal, cast

from edge_agent import ranges
from edge_agent.bandwidth import TokenBucket
from edge_agent.errors import EdgeConfigError, LogMissingError, LogUnreadableError, SpoolError
from edge_agent.ingest_client import IngestClient
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState
from shared.errors import InvalidInputError, UnavailableError
from shared.observability import event
from shared.transport.errors import RemoteError, RemoteInvalidError

logger = logging.getLogger("visc.edge.uploader")

Outcome = Literal["done", "failed", "idle", "skipped", "stopped"]
#: How logs of equal pin and priority are ordered: oldest first, or most uncertain first.
UploadOrder = Literal["oldest", "uncertainty"]


@dataclass(frozen=True)
class StepResult:
    """What one step did, and to which log."""

    outcome: Outcome
    log: str | None = None
    detail: str = ""


@dataclass
class UploadStats:
    """Counters for telemetry (read without a lock: each is one int)."""

    bytes_sent: int = 0
    chunks_sent: int = 0
    chunks_stored: int = 0
    logs_committed: int = 0
    failures: int = 0
    logs_rejected: int = 0


def permanent(err: RemoteError) -> bool:
    """Whether the ingest's error says the log cannot be uploaded as it is, whatever the retries."""
    if err.retryable is not None:
        return not err.retryable
    return isinstance(err, RemoteInvalidError)


def queue_order(state: SpoolLogState) -> tuple[bool, int, int, str]:
    """Sort key of the upload queue: pinned first, then higher priority, then oldest."""
    return (not state.pinned, -state.priority, state.created_ns, state.log)


def uncertainty_order(state: SpoolLogState) -> tuple[bool, int, bool, float, int, str]:
    """Sort key by what the model does not know: pinned first, then higher priority, then the
    highest score, logs without one last; ties oldest first."""
    score = state.score
    return (not state.pinned, -state.priority, score is None, -(score or 0.0),
            state.created_ns, state.log)  # fmt: skip


#: The sort key of each :data:`UploadOrder`.
ORDER_KEYS: dict[str, Callable[[SpoolLogState], tuple[Any, ...]]] = {
    "oldest": queue_order,
    "uncertainty": uncertainty_order,
}


class Uploader:
    """Uploads the spool's pending logs; ``close()`` ends its request threads."""

    def __init__(
        self,
        spool: Spool,
        client: IngestClient,
        *,
        in_flight: int = 4,
        bucket: TokenBucket | None = None,
        stop: threading.Event | None = None,
        progress_s: float = 0.25,
        order: UploadOrder = "oldest",
    ) -> None:
        if in_flight < 1:
            raise ValueError(f"in_flight must be >= 1, got {in_flight}")
        if order not in ORDER_KEYS:
            raise ValueError(f"order must be one of {', '.join(ORDER_KEYS)}, got {order!r}")
        self.order_key = ORDER_KEYS[order]
        self.spool = spool
        self.client = client
        self.max_window = in_flight
        self.window = float(in_flight)
        self.bucket = bucket
        self.stop = stop or threading.Event()
        self.progress_s = progress_s
        self.stats = UploadStats()
        self._pool = ThreadPoolExecutor(in_flight, thread_name_prefix="edge-upload")

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    def __enter__(self) -> Uploader:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def queue(self, problems: list[tuple[str, SpoolError]] | None = None) -> list[SpoolLogState]:
        """The logs still to upload, in the order they will go."""
        pending = (s for s in self.spool.entries(problems) if s.pending)
        return sorted(pending, key=self.order_key)

    def step(self) -> StepResult:
        """Upload (or finish uploading) the first log of the queue."""
        problems: list[tuple[str, SpoolError]] = []
        queue = self.queue(problems)
        for log, err in problems:
            event(logger, "spool_state_unusable", logging.ERROR, log=log, error=str(err))
        if problems and not queue:
            self.stats.failures += 1
            return StepResult("failed", problems[0][0], str(problems[0][1]))
        for state in queue:
            if self.spool.claim(state.log):
                try:
                    return self._upload(state.log)
                finally:
                    self.spool.release(state.log)
        return StepResult("idle")

    def _upload(self, log: str) -> StepResult:
        try:
            state = self.spool.state(log)
            if not state.pending:
                return StepResult("idle", log)
            status = self.client.status(state)
            if status.state in ("committed", "quarantined"):
                self._finish(state, status.state, status.object_key, status.reasons, True)
                return StepResult("done", log, status.state)
            state = self.spool.update(
                log, acked=status.have, state="uploading" if status.have else state.state
            )
            todo = ranges.missing(status.have, state.n_chunks)
            event(
                logger,
                "upload_start",
                log=log,
                size=state.size,
                chunks=state.n_chunks,
                missing=len(todo),
                window=int(self.window),
            )
            started = time.monotonic()
            if not self._send(state, todo):
                return StepResult("stopped", log)
            sent_s = time.monotonic() - started
            result = self.client.commit(state, _metadata(state))
            self._finish(
                state, result.state, result.object_key, result.reasons, result.duplicate,
                sent=len(todo), sent_s=sent_s,
            )  # fmt: skip
            return StepResult("done", log, result.state)
        except RemoteError as err:
            if not permanent(err):
                return self._failed(log, err)
            self.spool.update(log, state="rejected", reasons=(str(err),))
            self.stats.logs_rejected += 1
            event(logger, "upload_rejected", logging.ERROR, log=log, error=str(err),
                  code=err.code)  # fmt: skip
            return StepResult("skipped", log, str(err))
        except LogUnreadableError as err:
            moved = self.spool.mcap_path(log)
            if moved.exists():
                moved = self.spool.set_aside(moved, f"cannot read for upload: {err}")
                self.spool.state_path(log).unlink(missing_ok=True)
            event(logger, "upload_skipped", logging.ERROR, log=log, error=str(err), path=moved)
            return StepResult("skipped", log, str(err))
        except LogMissingError as err:  # evicted or set aside by the operator meanwhile
            return StepResult("skipped", log, str(err))
        except (UnavailableError, InvalidInputError, SpoolError, OSError, EdgeConfigError) as err:
            # the network, the server, the spool's own writes (e.g. a full disk), or no trusted
            # ingest key to check replies with: the log waits
            return self._failed(log, err)

    def _failed(self, log: str, err: Exception) -> StepResult:
        """A step that failed for now: counted and logged; the loop backs off and tries again."""
        self.stats.failures += 1
        event(
            logger,
            "upload_failed",
            logging.WARNING,
            log=log,
            error=str(err),
            window=int(self.window),
        )
        return StepResult("failed", log, str(err))

    def _send(self, state: SpoolLogState, todo: list[int]) -> bool:
        """Send chunks ``todo`` through the window; False when told to stop first."""
        pending = deque(todo)
        in_flight: dict[Future[bool], tuple[int, int, bytearray | None]] = {}
        # Full chunks are read into buffers reused across requests (at most one per request in
        # flight): no fresh chunk-sized allocation, and its page faults, per chunk.
        free: list[bytearray] = []
        error: BaseException | None = None
        acked, sent = state.acked, state.bytes_sent
        saved_at, unsaved = time.monotonic(), False
        path = self.spool.mcap_path(state.log)
        try:
            f = open(path, "rb")  # noqa: SIM115 (closed below)
        except OSError as err:
            raise LogUnreadableError(f"{path}: cannot open for upload: {err}") from err
        with f:
            while pending or in_flight:
                while (
                    pending
                    and error is None
                    and not self.stop.is_set()
                    and len(in_flight) < int(self.window)
                ):
                    index = pending.popleft()
                    buffer = free.pop() if free else None
                    data, buffer = _read_chunk(f.fileno(), state, index, buffer)
                    if self.bucket is not None:
                        self.bucket.take(len(data))
                    future = self._pool.submit(self.client.chunk, state, index, data)
                    in_flight[future] = (index, len(data), buffer)
                if not in_flight:
                    break
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in done:
                    index, size, buffer = in_flight.pop(future)
                    if buffer is not None:  # the request is over: Zenoh copied it as it sent
                        free.append(buffer)
                    try:
                        stored = future.result()
                    except Exception as err:  # re-raised below, once the window has drained
                        error = error or err
                        self.window = max(1.0, self.window / 2)
                        continue
                    acked, sent = ranges.add(acked, index), sent + size
                    self.stats.bytes_sent += size
                    self.stats.chunks_sent += 1
                    self.stats.chunks_stored += int(stored)
                    unsaved = True
                    if time.monotonic() - saved_at >= self.progress_s:
                        self._progress(state, acked, sent)
                        saved_at, unsaved = time.monotonic(), False
                    self.window = min(float(self.max_window), self.window + 1 / self.window)
        if unsaved:
            try:
                self._progress(state, acked, sent)
            except (SpoolError, OSError):
                if error is None:
                    raise
        if error is not None:
            raise error
        return not pending

    def _progress(
        self, state: SpoolLogState, acked: tuple[tuple[int, int], ...], sent: int
    ) -> None:
        """Write the acks so far to the log's sidecar."""
        self.spool.update(state.log, acked=acked, state="uploading", bytes_sent=sent)

    def _finish(
        self,
        state: SpoolLogState,
        outcome: str,
        object_key: str | None,
        reasons: tuple[str, ...],
        duplicate: bool,
        sent: int = 0,
        sent_s: float = 0.0,
    ) -> None:
        final = "committed" if outcome == "committed" else "quarantined"
        acked = ((0, state.n_chunks),) if final == "committed" else state.acked
        self.spool.update(
            state.log, state=final, object_key=object_key, reasons=reasons, acked=acked
        )
        if final == "committed":
            self.stats.logs_committed += 1
        level = logging.INFO if final == "committed" else logging.WARNING
        event(
            logger,
            f"upload_{final}",
            level,
            log=state.log,
            size=state.size,
            sha256=state.sha256,
            object_key=object_key,
            duplicate=duplicate,
            reasons=";".join(reasons),
            chunks_sent=sent,
            send_s=round(sent_s, 3),
        )


def _read_chunk(
    fd: int, state: SpoolLogState, index: int, buffer: bytearray | None
) -> tuple[bytes, bytearray | None]:
    """Chunk ``index``, and the reusable buffer holding it (None: a shorter, last chunk).

    A full chunk is read into ``buffer`` (a new one when None); the payload is that buffer
    (Zenoh sends a bytearray as it sends bytes), so it must not be reused before the request
    that carries it is over.
    """
    offset = index * state.chunk_size
    want = min(state.chunk_size, state.size - offset)
    try:
        if want == state.chunk_size:
            buffer = buffer if buffer is not None else bytearray(want)
            got = os.preadv(fd, [buffer], offset)
            data = cast(bytes, buffer)
        else:
            buffer, data = None, os.pread(fd, want, offset)
            got = len(data)
    except OSError as err:
        raise LogUnreadableError(f"{state.log}: cannot read chunk {index}: {err}") from err
    if got != want:
        raise LogUnreadableError(
            f"{state.log}: chunk {index} is {got} bytes on disk, expected {want} "
            "(the file changed after it was spooled)"
        )
    return data, buffer


def _metadata(state: SpoolLogState) -> dict[str, str]:
    doc = {
        "log": state.log,
        "source": state.source,
        "created_ns": str(state.created_ns),
        "priority": str(state.priority),
    }
    if state.origin is not None:
        doc["origin"] = state.origin[:256]
    return doc
