"""The deleter: keeps the spool under its disk quota, one eviction per :meth:`Deleter.step`.

Eviction policy, in order, oldest first within each class:

1. ``committed`` logs (the server stored them);
2. ``quarantined`` logs (the server holds them, set aside for review);
3. only when ``allow_evict_unuploaded`` is set: every other log (recorded, uploading, rejected)
   and the files set aside under ``broken/``, pinned logs last.

A log the uploader is working on is never evicted under it. When the spool is over quota and
nothing more may go, the deleter reports ``full``; the recorder pauses until it is not.

Label shards (``labels/``, :mod:`edge_agent.labelling`) count against the quota but are never
evicted on their own: a log's shard and labelling record go with the log
(:meth:`~edge_agent.spool.Spool.remove`: the log, its sidecar, then its labels), and ``freed``
counts them. Labels whose log is gone (a crash between those unlinks) are dropped first, before
any log is evicted.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState
from shared.observability import event

logger = logging.getLogger("visc.edge.deleter")

Outcome = Literal["evicted", "ok", "full"]


@dataclass(frozen=True)
class DeleteResult:
    """What one step did: evicted ``log`` (freeing ``freed`` bytes), found room, or is full."""

    outcome: Outcome
    usage: int
    quota: int
    log: str | None = None
    freed: int = 0


class Deleter:
    """Evicts what the policy allows while the spool is over quota; ``full`` is an Event."""

    def __init__(self, spool: Spool, quota_bytes: int, allow_evict_unuploaded: bool = False):
        self.spool = spool
        self.quota = quota_bytes
        self.allow_evict_unuploaded = allow_evict_unuploaded
        self.full = threading.Event()

    def candidates(self) -> list[SpoolLogState | Path]:
        """What may be evicted now, in eviction order."""
        states = [s for s in self.spool.entries() if not self.spool.busy(s.log)]
        chosen: list[SpoolLogState | Path] = [s for s in states if s.state == "committed"]
        chosen += [s for s in states if s.state == "quarantined"]
        if self.allow_evict_unuploaded:
            others = sorted(
                (s for s in states if not s.on_server),
                key=lambda s: (s.pinned, s.created_ns, s.log),
            )
            chosen += others
            chosen += self.spool.broken_files()
        return chosen

    def step(self) -> DeleteResult:
        """Evict one item if over quota; say whether there is room."""
        usage = self.spool.usage_bytes()
        if usage <= self.quota:
            if self.full.is_set():
                self.full.clear()
                event(logger, "spool_room", usage=usage, quota=self.quota)
            return DeleteResult("ok", usage, self.quota)
        orphans = self.spool.drop_orphan_labels()
        if orphans:
            event(logger, "spool_orphan_labels", freed=orphans, usage=usage - orphans)
            return DeleteResult("evicted", usage - orphans, self.quota, None, orphans)
        for victim in self.candidates():
            if isinstance(victim, Path):
                freed = _remove_broken(victim)
                name, state = victim.name, "broken"
            else:
                freed = self.spool.remove(victim.log)
                name, state = victim.log, victim.state
            level = logging.INFO if state in ("committed", "quarantined") else logging.WARNING
            event(
                logger,
                "spool_evicted",
                level,
                log=name,
                state=state,
                freed=freed,
                usage=usage - freed,
                quota=self.quota,
            )
            return DeleteResult("evicted", usage - freed, self.quota, name, freed)
        if not self.full.is_set():
            self.full.set()
            event(
                logger,
                "spool_full",
                logging.ERROR,
                usage=usage,
                quota=self.quota,
                allow_evict_unuploaded=self.allow_evict_unuploaded,
            )
        return DeleteResult("full", usage, self.quota)


def _remove_broken(path: Path) -> int:
    freed = 0
    for p in (path, path.with_name(path.name + ".reason.json")):
        try:
            freed += p.stat().st_size
            p.unlink()
        except FileNotFoundError:
            pass
    return freed
