"""The spool: every log this vehicle holds, on disk, with its upload state beside it.

Layout under the spool root::

    recording/<log>.mcap.part   the segment being written (salvaged on restart if left over)
    ready/<log>.mcap            a finished log, waiting for upload or already uploaded
    ready/<log>.json            its state sidecar (:mod:`edge_agent.state`)
    broken/<name>               files set aside, each with <name>.reason.json saying why
    labels/<log>.labels.npz     the label shard the vehicle made of ready/<log>.mcap
    labels/<log>.json           its labelling state (:mod:`edge_agent.labelling`)

A file enters ``ready/`` only complete and fsynced, by rename. A ``ready/<log>.mcap`` without a
sidecar (a crash between the rename and the sidecar, or a file dropped in by hand) is adopted on
the next scan: hashed, and given a fresh ``recorded`` state.

The quota counts every folder, ``labels/`` included. A log's labels go only with the log
(:meth:`Spool.remove`): the log first, then its sidecar, then its labelling state and shard, so a
crash between the steps leaves at worst labels without a log, which
:meth:`Spool.drop_orphan_labels` removes; never a kept log without the labels it had.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from edge_agent.errors import LogMissingError, SpoolError, SpoolStateError
from edge_agent.state import SpoolLogState, read_state, write_atomic, write_state
from shared.files import atomic_writer, fsync_dir, sweep_temporaries
from shared.ids import log_id, sha256_file, vehicle_id
from shared.labels import SUFFIX as LABELS_SUFFIX
from shared.transport.messages import encode_json

ClockNs = Callable[[], int]
_PART = ".mcap.part"
#: A sidecar without its log is dropped once this old (an import may be between its steps).
ORPHAN_AGE_NS = 600 * 1_000_000_000


class Spool:
    """The spool directory of one vehicle; safe to share between the agent's threads."""

    def __init__(
        self,
        root: Path,
        vehicle: str,
        chunk_size: int,
        clock_ns: ClockNs = time.time_ns,
        *,
        create: bool = True,
    ) -> None:
        """``create=False``: a reader's view (``visc edge status``), which makes no folder."""
        self.root = Path(root)
        self.vehicle = vehicle_id(vehicle)
        self.chunk_size = chunk_size
        self.clock_ns = clock_ns
        self.recording = self.root / "recording"
        self.ready = self.root / "ready"
        self.broken = self.root / "broken"
        self.labels = self.root / "labels"
        self._lock = threading.RLock()
        self._busy: set[str] = set()
        if not create:
            return
        try:
            for d in (self.recording, self.ready, self.broken, self.labels):
                d.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise SpoolError(f"{self.root}: cannot create the spool: {err}") from err

    # --- paths and ids ----------------------------------------------------------------------
    def mcap_path(self, log: str) -> Path:
        return self.ready / f"{log_id(log)}.mcap"

    def state_path(self, log: str) -> Path:
        return self.ready / f"{log_id(log)}.json"

    def label_shard_path(self, log: str) -> Path:
        return self.labels / f"{log_id(log)}{LABELS_SUFFIX}"

    def label_state_path(self, log: str) -> Path:
        return self.labels / f"{log_id(log)}.json"

    def part_path(self, log: str) -> Path:
        return self.recording / f"{log_id(log)}{_PART}"

    def parts(self) -> list[Path]:
        """Segments left in ``recording/`` (by a crash, or open now)."""
        return sorted(self.recording.glob(f"*{_PART}"))

    def open_segment(self) -> str | None:
        """The log id of the newest segment in ``recording/`` (the one being written), if any."""
        parts = self.parts()
        return parts[-1].name.removesuffix(_PART) if parts else None

    def new_log_id(self) -> str:
        """``<vehicle>-<UTC yyyymmddThhmmss>-<seq>``, unused in the spool."""
        stamp = datetime.fromtimestamp(self.clock_ns() / 1e9, UTC).strftime("%Y%m%dT%H%M%S")
        with self._lock:
            seq = 0
            while True:
                # Ids are at most 64 characters: a long vehicle id is cut (the key path names
                # the vehicle anyway, so the prefix is only a reader's aid).
                tail = f"-{stamp}-{seq:04d}"
                log = log_id(f"{self.vehicle[: 64 - len(tail)].rstrip('.')}{tail}")
                taken = (self.mcap_path(log), self.part_path(log), self.broken / f"{log}{_PART}")
                if not any(p.exists() for p in taken):
                    return log
                seq += 1

    # --- states -----------------------------------------------------------------------------
    def entries(
        self, problems: list[tuple[str, SpoolError]] | None = None, *, adopt: bool = True
    ) -> list[SpoolLogState]:
        """Every log in ``ready/`` with its state (adopting files that have none), oldest first.

        A log whose state cannot be read or written is left out, and added to ``problems``
        (``(log, error)``) when given, so one bad file never hides the others. With
        ``adopt=False`` (a reader in another process than the agent's) nothing is written or
        dropped: a log without a valid state is one of the ``problems``.
        """
        states = []
        for path in sorted(self.ready.glob("*.mcap")):
            log = path.name.removesuffix(".mcap")
            try:
                states.append(self.state(log) if adopt else self._read(log))
            except LogMissingError:
                continue  # evicted or set aside meanwhile
            except SpoolError as err:
                if problems is not None:
                    problems.append((log, err))
        if adopt:
            for sidecar in self.ready.glob("*.json"):
                self._drop_orphan(sidecar)
        return sorted(states, key=lambda s: (s.created_ns, s.log))

    def _read(self, log: str) -> SpoolLogState:
        """The state of ``log`` as its sidecar has it, adopting nothing."""
        sidecar = self.state_path(log)
        try:
            return read_state(sidecar)
        except FileNotFoundError as err:
            if not self.mcap_path(log).exists():
                raise LogMissingError(f"{self.mcap_path(log)}: no such log in the spool") from err
            raise SpoolStateError(f"{sidecar}: no state yet (the agent adopts the log)") from err

    def state(self, log: str) -> SpoolLogState:
        """The state of ``log`` (adopting the file if it has no valid sidecar)."""
        with self._lock:
            mcap = self.mcap_path(log)
            if not mcap.exists():
                raise LogMissingError(f"{mcap}: no such log in the spool")
            try:
                return read_state(self.state_path(log))
            except (FileNotFoundError, SpoolStateError):
                return self._adopt(log, source="adopted")

    def save(self, state: SpoolLogState) -> SpoolLogState:
        """Write ``state`` as its log's sidecar."""
        with self._lock:
            write_state(self.state_path(state.log), state)
        return state

    def update(self, log: str, **changes: Any) -> SpoolLogState:
        """Read, change and write back ``log``'s state (one lock, so threads never interleave)."""
        with self._lock:
            return self.save(self.state(log).model_copy(update=changes))

    def _adopt(
        self, log: str, source: str, priority: int = 0, pinned: bool = False
    ) -> SpoolLogState:
        mcap = self.mcap_path(log)
        try:
            digest, size = sha256_file(mcap), mcap.stat().st_size
        except FileNotFoundError as err:
            raise LogMissingError(f"{mcap}: no such log in the spool") from err
        except OSError as err:
            raise SpoolError(f"{mcap}: cannot read: {err}") from err
        state = SpoolLogState(
            log=log,
            vehicle=self.vehicle,
            sha256=digest,
            size=size,
            chunk_size=self.chunk_size,
            created_ns=self.clock_ns(),
            source=source,
            priority=priority,
            pinned=pinned,
        )
        return self.save(state)

    def _drop_orphan(self, sidecar: Path) -> None:
        # A sidecar whose log is gone is what an eviction interrupted between its two unlinks,
        # or an import in progress in another process (its log is renamed in just after).
        if sidecar.name.startswith(".") or sidecar.with_suffix(".mcap").exists():
            return
        with self._lock:
            try:
                state = read_state(sidecar)
            except FileNotFoundError:
                return
            except SpoolStateError:
                state = None
            stale = state is None or self.clock_ns() - state.created_ns > ORPHAN_AGE_NS
            if not sidecar.with_suffix(".mcap").exists() and (
                stale or (state is not None and state.on_server)
            ):
                sidecar.unlink(missing_ok=True)

    # --- adding and removing ----------------------------------------------------------------
    def publish(self, part: Path, log: str, source: str = "recorder") -> SpoolLogState:
        """Move a finished, fsynced segment into ``ready/`` and give it its state."""
        with self._lock:
            try:
                os.replace(part, self.mcap_path(log))
                fsync_dir(self.ready)
                fsync_dir(part.parent)
            except OSError as err:
                raise SpoolError(f"{part}: cannot move into {self.ready}: {err}") from err
            return self._adopt(log, source=source)

    def add_file(
        self, path: Path, *, log: str | None = None, priority: int = 0, pinned: bool = False
    ) -> SpoolLogState:
        """Copy an existing log (e.g. a user's bag) into the spool for upload.

        The sidecar is written before the log is renamed into ``ready/``, so a running agent
        never sees the log without its priority (another process may be adding it).
        """
        log = log_id(log) if log is not None else self.new_log_id()
        target = self.mcap_path(log)
        with self._lock:
            if target.exists():
                raise SpoolError(f"{target}: a log with this id is already in the spool")
            try:
                with open(path, "rb") as src, atomic_writer(target) as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
                    dst.flush()
                    tmp = Path(dst.name)
                    state = SpoolLogState(
                        log=log,
                        vehicle=self.vehicle,
                        sha256=sha256_file(tmp),
                        size=tmp.stat().st_size,
                        chunk_size=self.chunk_size,
                        created_ns=self.clock_ns(),
                        source="import",
                        origin=Path(path).name,
                        priority=priority,
                        pinned=pinned,
                    )
                    self.save(state)  # before the log is in place (the docstring says why)
            except (OSError, ValueError) as err:
                self.state_path(log).unlink(missing_ok=True)
                raise SpoolError(f"{path}: cannot copy into the spool: {err}") from err
            return state

    def remove(self, log: str) -> int:
        """Delete a log, its sidecar and its labels; returns the bytes freed."""
        with self._lock:
            mcap, sidecar = self.mcap_path(log), self.state_path(log)
            labels = (self.label_state_path(log), self.label_shard_path(log))
            freed = 0
            # the log first: a sidecar or labels alone are orphans, dropped on a later scan
            for path in (mcap, sidecar, *labels):
                try:
                    freed += path.stat().st_size
                    path.unlink()
                except FileNotFoundError:
                    pass
                except OSError as err:
                    raise SpoolError(f"{path}: cannot delete: {err}") from err
            fsync_dir(self.ready)
            if self.labels.is_dir():
                fsync_dir(self.labels)
            return freed

    def drop_orphan_labels(self) -> int:
        """Delete the labels (state and shard) of logs no longer in ``ready/``; bytes freed."""
        freed = 0
        if not self.labels.is_dir():
            return 0
        names = {p.name.removesuffix(".json") for p in self.labels.glob("*.json")}
        names |= {p.name.removesuffix(LABELS_SUFFIX) for p in self.labels.glob(f"*{LABELS_SUFFIX}")}
        for log in sorted(n for n in names if not n.startswith(".")):
            with self._lock:
                if self.mcap_path(log).exists():
                    continue
                for path in (self.label_state_path(log), self.label_shard_path(log)):
                    try:
                        freed += path.stat().st_size
                        path.unlink()
                    except FileNotFoundError:
                        pass
        return freed

    def set_aside(self, path: Path, reason: str, **fields: Any) -> Path:
        """Move ``path`` to ``broken/`` with a ``.reason.json`` beside it; returns the new path."""
        with self._lock:
            target = self.broken / path.name
            n = 1
            while target.exists():
                target = self.broken / f"{path.name}.{n}"
                n += 1
            doc = {"file": path.name, "reason": reason, "at_ns": self.clock_ns(), **fields}
            write_atomic(target.with_name(target.name + ".reason.json"), encode_json(doc))
            try:
                os.replace(path, target)
                fsync_dir(self.broken)
                fsync_dir(path.parent)
            except OSError as err:
                raise SpoolError(f"{path}: cannot set aside: {err}") from err
            return target

    @contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the spool's lock (no log is removed or adopted meanwhile, in this process)."""
        with self._lock:
            yield

    # --- claims (in-process: the uploader's current log is never evicted under it) ----------
    def claim(self, log: str) -> bool:
        with self._lock:
            if log in self._busy:
                return False
            self._busy.add(log)
            return True

    def release(self, log: str) -> None:
        with self._lock:
            self._busy.discard(log)

    def busy(self, log: str) -> bool:
        with self._lock:
            return log in self._busy

    def sweep_temporaries(self) -> int:
        """Remove the temporary files of writes a crash cut short (each has a unique name, so
        none is reused), once older than an import may take; how many."""
        now = lambda: self.clock_ns() / 1e9  # noqa: E731
        age_s = ORPHAN_AGE_NS / 1e9
        folders = (self.recording, self.ready, self.broken, self.labels)
        return sum(sweep_temporaries(d, older_than_s=age_s, now=now) for d in folders)

    # --- usage ------------------------------------------------------------------------------
    def usage_bytes(self) -> int:
        """Bytes of every file in the spool (recording, ready, broken, labels)."""
        total = 0
        for d in (self.recording, self.ready, self.broken, self.labels):
            try:
                entries = list(os.scandir(d))
            except FileNotFoundError:
                continue  # a reader's view of a spool not made yet
            for entry in entries:
                try:
                    if entry.is_file(follow_symlinks=False):
                        total += entry.stat(follow_symlinks=False).st_size
                except FileNotFoundError:
                    continue
        return total

    def broken_files(self) -> list[Path]:
        """Files set aside (without their reason files), oldest name first."""
        if not self.broken.is_dir():
            return []  # a reader's view of a spool not made yet
        return sorted(p for p in self.broken.iterdir() if not p.name.endswith(".reason.json"))
