"""The ingest's queryables, answered by workers that take each query straight from Zenoh.

:func:`shared.transport.rpc.serve` with several workers runs a Python callback in Zenoh's
thread that hands each query to a thread pool: two thread hand-offs (and two GIL
acquisitions) per request before the handler runs. Here the queryable delivers into a bounded
Zenoh FIFO channel and ``workers`` threads each block in ``recv`` on it (the GIL released), so a
query reaches the thread that answers it in one hand-off; when the channel is full, Zenoh holds
further queries back instead of queueing their payloads without bound.

Replies follow :mod:`shared.transport.rpc`: the handler's bytes, or an error reply
``{"code", "message"}`` (a library error's code; ``internal`` without its message otherwise).
:meth:`PulledService.close` undeclares the queryable, which closes the channel: the workers
answer what was already queued, then stop.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Self

import zenoh

from shared.transport.errors import TransportError, error_code
from shared.transport.messages import JSON_ENCODING, encode_json
from shared.transport.rpc import Handler
from shared.transport.session import zenoh_message


def reply_error(query: zenoh.Query, err: BaseException) -> None:
    """Answer ``query`` with the error reply of ``err`` (nobody to tell if it is gone)."""
    code = error_code(err)
    message = str(err) if code != "internal" else f"internal error ({type(err).__name__})"
    with contextlib.suppress(zenoh.ZError):
        query.reply_err(encode_json({"code": code, "message": message}), encoding=JSON_ENCODING)


def answer(query: zenoh.Query, handler: Handler) -> bool:
    """Run ``handler`` on one query and reply; True when it replied with a result."""
    with query:  # leaving drops the query, which ends it at once on the querier's side
        try:
            body = query.payload.to_bytes() if query.payload is not None else b""
            attached = query.attachment.to_bytes() if query.attachment is not None else None
            result = handler(str(query.key_expr), body, attached)
            if not isinstance(result, bytes | bytearray | memoryview):
                raise TypeError(f"handler returned {type(result).__name__}, not bytes")
            query.reply(query.key_expr, bytes(result))
            return True
        except Exception as err:
            reply_error(query, err)
            return False


class PulledService:
    """A queryable whose queries ``workers`` threads take from a Zenoh channel and answer."""

    def __init__(
        self, session: zenoh.Session, selector: str, handler: Handler, workers: int, capacity: int
    ) -> None:
        if workers < 1 or capacity < 1:
            raise ValueError(f"workers and capacity must be >= 1, got {workers}, {capacity}")
        self.selector = selector
        self._handler = handler
        self._lock = threading.Lock()
        self.served = 0
        self.failed = 0
        try:
            queryable = session.declare_queryable(
                selector, zenoh.handlers.FifoChannel(capacity), complete=True
            )
        except zenoh.ZError as err:
            raise TransportError(f"cannot serve {selector!r}: {zenoh_message(err)}") from err
        self._queryable: zenoh.Queryable[zenoh.handlers.Handler[zenoh.Query]] | None = queryable
        # Receive on the handler, not the queryable: undeclaring the queryable while a worker
        # blocks in the queryable's own recv fails ("Already borrowed").
        self._channel = queryable.handler
        self._threads = [
            threading.Thread(target=self._work, name=f"ingest-{selector}-{i}", daemon=True)
            for i in range(workers)
        ]
        for thread in self._threads:
            thread.start()

    def _work(self) -> None:
        while True:
            try:
                query = self._channel.recv()
            except zenoh.ZError:  # the channel is closed (undeclared) and empty
                return
            ok = answer(query, self._handler)
            with self._lock:
                if ok:
                    self.served += 1
                else:
                    self.failed += 1

    def close(self) -> None:
        """Undeclare the queryable, answer what is queued, and wait for the workers."""
        with self._lock:
            queryable, self._queryable = self._queryable, None
        if queryable is not None:
            queryable.undeclare()
        for thread in self._threads:
            thread.join()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def serve_pulled(
    session: zenoh.Session,
    selector: str,
    handler: Handler,
    *,
    workers: int,
    capacity: int | None = None,
) -> PulledService:
    """Answer every request on ``selector`` with ``handler`` from ``workers`` threads.

    ``capacity``: queries queued for the workers before Zenoh holds more back (default four
    per worker, at least 16).
    """
    return PulledService(session, selector, handler, workers, capacity or max(16, 4 * workers))
