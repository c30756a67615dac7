"""Group commit: writes that arrive together share one durability barrier.

A writer puts its bytes in place (without syncing), then calls :meth:`GroupCommit.commit` with a
description of what it wrote. The first caller to find no flush running becomes the flusher: it
takes every item queued so far and calls ``flush(batch)`` once, outside the lock, while new
writers queue behind it for the next batch. ``commit`` returns only after a flush whose batch
held the caller's item returned, so a caller that acknowledges after ``commit`` never
acknowledges anything that is not durable. When a flush raises, every item of its batch gets
that error (nothing in it is known durable) and the next batch starts afresh.

``max_flushers`` (default 1) lets that many batches flush at once: more overlap, smaller batches.
Each waiter sleeps on its own condition and is woken only when its batch is done, or, as the
oldest waiter, when it may flush the next batch (no herd of wake-ups per flush).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class _Ticket(Generic[T]):
    item: T
    wake: threading.Condition  # on the barrier's lock: each waiter is woken on its own
    taken: bool = False  # in a batch being flushed
    done: bool = False
    error: BaseException | None = None


@dataclass
class GroupCommitStats:
    """How many flushes ran and how many items they made durable."""

    flushes: int = 0
    items: int = 0
    failed_flushes: int = 0
    largest_batch: int = 0

    def plus(self, other: GroupCommitStats) -> GroupCommitStats:
        """The counts of both (the larger largest batch)."""
        return GroupCommitStats(
            self.flushes + other.flushes,
            self.items + other.items,
            self.failed_flushes + other.failed_flushes,
            max(self.largest_batch, other.largest_batch),
        )


@dataclass
class GroupCommit(Generic[T]):
    """One durability barrier (e.g. per file pair): ``flush`` makes a batch of items durable."""

    flush: Callable[[list[T]], None]
    max_flushers: int = 1
    stats: GroupCommitStats = field(default_factory=GroupCommitStats)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _queue: list[_Ticket[T]] = field(default_factory=list, repr=False)
    _flushing: int = field(default=0, repr=False)

    @property
    def queued(self) -> int:
        """Items waiting for the next flush (not the one running)."""
        with self._lock:
            return len(self._queue)

    def commit(self, item: T) -> None:
        """Return once ``item`` is durable (a flush covering it returned); raise its error."""
        with self._lock:
            ticket = _Ticket(item, threading.Condition(self._lock))
            self._queue.append(ticket)
            while not ticket.done:
                if not ticket.taken and self._flushing < self.max_flushers:
                    self._lead()  # flushes the queue, this ticket included
                else:
                    ticket.wake.wait()
        if ticket.error is not None:
            raise ticket.error

    def _lead(self) -> None:
        """Flush everything queued; called and returns with the lock held."""
        batch, self._queue = self._queue, []
        for ticket in batch:
            ticket.taken = True
        self._flushing += 1
        error: BaseException | None = None
        self._lock.release()
        try:
            self.flush([t.item for t in batch])
        except Exception as err:  # each waiter re-raises it; nothing in the batch is durable
            error = err
        except BaseException:  # a stop in the flusher's thread: the others just fail
            error = OSError("the flush of this batch was interrupted")
            raise
        finally:
            self._lock.acquire()
            self._flushing -= 1
            for ticket in batch:
                ticket.done, ticket.error = True, error
                ticket.wake.notify()
            if self._queue:  # the oldest waiter flushes the next batch (only it is woken)
                self._queue[0].wake.notify()
            self.stats.flushes += 1
            self.stats.items += len(batch)
            self.stats.largest_batch = max(self.stats.largest_batch, len(batch))
            if error is not None:
                self.stats.failed_flushes += 1
