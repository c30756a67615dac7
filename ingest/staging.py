"""Uploads in progress, kept durably on local disk until their commit, written in place.

Layout under the staging directory, for one upload ``{vehicle}/{log}/{log_sha256}/``:

* ``data`` -- the log itself: each chunk is written at its offset (a sparse file until every
  chunk is in), so a complete upload *is* the log and nothing is assembled at commit;
* ``journal`` -- one fixed-size record per durable chunk (offset, length, sha256, CRC32),
  appended only after the chunk's bytes were ``fdatasync``-ed, then ``fdatasync``-ed itself;
* ``claim`` -- the log size the upload claims (8 bytes, little-endian), written once when the
  upload is admitted: every later chunk must claim the same size.

A chunk is acknowledged only when its record is durable, and a record exists only for bytes that
are durable, so a crash (process or machine) anywhere loses no acknowledged chunk: bytes without
a record are simply not held and get sent again. A record torn by a crash fails its CRC and is cut
off when the journal is next read. Both files are created once per upload (with one directory
fsync), so nothing per chunk touches a directory.

Group commit: chunks of one upload that arrive together (the agent keeps several in flight and
the service has several workers) each ``pwrite`` their bytes, then pass two barriers in turn
(:class:`~ingest.group_commit.GroupCommit`): the data barrier, where one ``fdatasync`` of the
data file covers every chunk written before it started, then the journal barrier, where one
append of all the waiting chunks' records and one ``fdatasync`` of the journal make them held.
Only then is a chunk acknowledged. Each barrier has one flusher at a time, and the two run side
by side (batch N's records while batch N+1's data), so the order data-then-record holds for
every chunk while a batch of N chunks costs two ``fdatasync`` calls instead of 2N.

A duplicate chunk (same range and sha256 as a record) is a no-op; another sha256 for a held range
is refused. With ``prefix_hash``, a background thread hashes the data file's gap-free prefix as
chunks become durable (:mod:`ingest.prefix_hash`), so :meth:`Staging.log_sha256` at commit only
hashes the tail.

Quotas: with a :class:`~ingest.quota.StagingQuota`, the first chunk of a new upload is
admitted against the per-vehicle and total bounds (on its claimed ``log_size``) before anything
is created, and every upload is counted until it is removed or swept; at start the open uploads
are counted again from their ``claim`` files. :meth:`Staging.sweep_abandoned` runs while the
service runs too (:mod:`ingest.sweeper`): it skips an upload a chunk or a commit is at work on,
and moves the others out of the way (renamed to a dot name) before deleting them, so a chunk
that arrives meanwhile starts a new upload instead of writing into a half-deleted one.

Once the store has taken the data file by hard link (its link count is above one, or the commit
sealed it in this process), no chunk writes into it again. One process holds the
directory at a time (an exclusive ``flock`` on ``.staging.lock``). Names starting with ``.`` are
the service's own (the lock, the replay guard's database); ids never start with ``.``.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import os
import queue
import shutil
import struct
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from ingest.errors import ConflictError, StagingBusyError, UploadSweptError
from ingest.group_commit import GroupCommit, GroupCommitStats
from ingest.prefix_hash import PrefixHash, hash_file
from ingest.quota import StagingQuota
from shared.files import fsync_dir
from shared.ids import log_id, validate_sha256, vehicle_id

BLOCK: Final = 1 << 20
DATA: Final = "data"
JOURNAL: Final = "journal"
CLAIM: Final = "claim"
_CLAIM: Final = struct.Struct("<Q")
_SWEPT: Final = ".swept"
LOCK: Final = ".staging.lock"
_RECORD: Final = struct.Struct("<QI32s")
_RECORD_SIZE: Final = _RECORD.size + 4
_CACHED_IDLE: Final = 256


def file_sha256(path: Path) -> str:
    """The hex sha256 of a local file, read in blocks."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(BLOCK):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class Sealed:
    """A complete upload closed to chunk writes: its data file (the log) and its size."""

    path: Path
    size: int


Span = tuple[int, int]
#: What a chunk written in place needs made durable: its range and sha256.
Written = tuple[Span, bytes]


@dataclass
class _Upload:
    """What this process knows of one upload: durable and in-flight ranges, its barriers."""

    data_barrier: GroupCommit[Span]
    journal_barrier: GroupCommit[Written]
    prefix: PrefixHash
    durable: dict[Span, bytes] = field(default_factory=dict)
    pending: dict[Span, bytes] = field(default_factory=dict)
    sealed: bool = False
    gone: bool = False  # swept while this object was in use: no chunk may go into it
    claim: int | None = None  # the claimed log size (None: an upload from an older layout)
    # One chunk of an upload copied into the page cache at a time: concurrent writers of one
    # file queue on its inode lock anyway, and spinning there cost CPU (measured: ~10 % of the
    # ingest's CPU per chunk with 8 workers); waiting on a Python lock sleeps instead.
    writing: threading.Lock = field(default_factory=threading.Lock)
    done: threading.Condition = field(default_factory=lambda: threading.Condition(threading.Lock()))


@dataclass(frozen=True)
class Flushes:
    """What the barriers did: flushes of each file and the largest batch of each."""

    data: GroupCommitStats = field(default_factory=GroupCommitStats)
    journal: GroupCommitStats = field(default_factory=GroupCommitStats)

    def plus(self, other: Flushes) -> Flushes:
        return Flushes(self.data.plus(other.data), self.journal.plus(other.journal))


def _flushes(upload: _Upload) -> Flushes:
    return Flushes(upload.data_barrier.stats, upload.journal_barrier.stats)


def _record(span: Span, digest: bytes) -> bytes:
    body = _RECORD.pack(span[0], span[1], digest)
    return body + struct.pack("<I", zlib.crc32(body))


def _read_journal(path: Path) -> dict[tuple[int, int], bytes]:
    """The durable records of a journal; a torn or corrupt tail is cut off the file."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return {}
    records: dict[tuple[int, int], bytes] = {}
    good = 0
    for start in range(0, len(raw) - _RECORD_SIZE + 1, _RECORD_SIZE):
        body = raw[start : start + _RECORD.size]
        (crc,) = struct.unpack_from("<I", raw, start + _RECORD.size)
        if zlib.crc32(body) != crc:
            break
        offset, length, digest = _RECORD.unpack(body)
        records.setdefault((offset, length), digest)  # the first record of a range wins
        good = start + _RECORD_SIZE
    if good != len(raw):
        with path.open("r+b") as f:
            f.truncate(good)
            os.fsync(f.fileno())
    return records


def _read_claim(directory: Path) -> int | None:
    """The log size an upload claims, from its ``claim`` file (None: none, or torn)."""
    try:
        raw = (directory / CLAIM).read_bytes()
    except OSError:
        return None
    return _CLAIM.unpack(raw)[0] if len(raw) == _CLAIM.size else None


def hold_directory(root: Path) -> int:
    """Lock ``root`` for this process (an exclusive ``flock`` on its ``.staging.lock``); the
    descriptor, whose close releases it.

    Raises:
        StagingBusyError: another process holds it.
    """
    fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        raise StagingBusyError(
            f"staging directory {root} is in use by another ingest process"
        ) from err
    return fd


def _append_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _pwrite_all(fd: int, data: bytes, offset: int) -> None:
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written


class Staging:
    """The staging directory of one ingest service (one process per directory)."""

    def __init__(
        self,
        root: Path,
        *,
        fsync: Callable[[int], None] = os.fdatasync,
        group_commit: bool = True,
        flushers: int = 1,
        prefix_hash: bool = False,
        quota: StagingQuota | None = None,
    ) -> None:
        """Hold ``root`` (exclusively); ``fsync`` makes a file descriptor's data durable.

        With ``group_commit`` False every chunk makes its own two flushes (data, then journal)
        as soon as it is written; same durability, more ``fsync`` calls. ``flushers``: batches
        of one upload that may flush at once, at each barrier. ``prefix_hash``: hash each
        upload's gap-free prefix in a background thread while chunks arrive (else
        :meth:`log_sha256` hashes the whole file at commit). ``quota``: admit new uploads
        against it (the uploads already on disk are counted now); None = no bounds.
        """
        self.root = Path(root)
        self._fsync = fsync
        self.group_commit = group_commit
        self._flushers = flushers
        self.stats = Flushes()  # of uploads no longer cached; see :meth:`flush_stats`
        self.root.mkdir(parents=True, exist_ok=True)
        # The in-flight state below lives in this process: a second process on the same
        # directory could acknowledge two different chunks for one range, so it is refused.
        self._lock_fd: int | None = hold_directory(self.root)
        self._lock = threading.Lock()
        self._uploads: OrderedDict[Path, _Upload] = OrderedDict()
        self.quota = quota
        if quota is not None:
            self._count_open(quota)
        self._hash_queue: queue.SimpleQueue[PrefixHash | None] = queue.SimpleQueue()
        self._hasher: threading.Thread | None = None
        if prefix_hash:
            self._hasher = threading.Thread(
                target=self._hash_forever, name="staging-prefix-hash", daemon=True
            )
            self._hasher.start()

    def _uploads_on_disk(self) -> Iterator[Path]:
        for directory in self.root.glob("*/*/*"):
            if directory.is_dir() and not directory.name.startswith("."):
                yield directory

    def _count_open(self, quota: StagingQuota) -> None:
        """Count every upload on disk against ``quota`` (at start)."""
        for directory in self._uploads_on_disk():
            try:
                data = (directory / DATA).stat()
            except OSError:
                data = None
            written = data.st_blocks * 512 if data is not None else 0
            claim = _read_claim(directory)
            if claim is None:  # an older layout: what is there is all it is known to claim
                claim = data.st_size if data is not None else 0
            quota.restore(directory, directory.parent.parent.name, claim, written)

    def _hash_forever(self) -> None:
        while (prefix := self._hash_queue.get()) is not None:
            # A file removed meanwhile (upload committed or dropped): nothing left to hash.
            with contextlib.suppress(OSError):
                prefix.advance()

    def close(self) -> None:
        """Release the directory for another process (idempotent)."""
        hasher, self._hasher = self._hasher, None
        if hasher is not None:
            self._hash_queue.put(None)
            hasher.join()
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)

    def upload_dir(self, vehicle: str, log: str, log_sha256: str) -> Path:
        """Where one upload lives (ids and hash validated: no traversal)."""
        return self.root / vehicle_id(vehicle) / log_id(log) / validate_sha256(log_sha256)

    def data_path(self, vehicle: str, log: str, log_sha256: str) -> Path:
        """The upload's data file: the log, chunks at their offsets."""
        return self.upload_dir(vehicle, log, log_sha256) / DATA

    def _upload(self, directory: Path) -> _Upload:
        """The cached state of one upload (loaded from its journal); call under ``_lock``."""
        upload = self._uploads.get(directory)
        if upload is None:
            durable = _read_journal(directory / JOURNAL)
            upload = _Upload(
                GroupCommit(functools.partial(self._flush_data, directory), self._flushers),
                GroupCommit(functools.partial(self._flush_journal, directory), self._flushers),
                PrefixHash(directory / DATA, durable),
                durable=durable,
                claim=_read_claim(directory),
            )
            self._uploads[directory] = upload
            if durable and self._hasher is not None:  # e.g. after a restart: from the file
                self._hash_queue.put(upload.prefix)
            idle = [d for d, u in self._uploads.items() if not u.pending and d != directory]
            for stale in idle[: max(0, len(self._uploads) - _CACHED_IDLE)]:
                self._retire(self._uploads.pop(stale))
        self._uploads.move_to_end(directory)
        return upload

    def write_chunk(
        self,
        vehicle: str,
        log: str,
        log_sha256: str,
        index: int,
        data: bytes,
        sha256: str,
        *,
        chunk_size: int,
        log_size: int | None = None,
    ) -> bool:
        """Store a chunk durably at ``index * chunk_size``; False when already held.

        ``log_size`` is the size the upload claims: the first chunk of an upload is admitted
        against the quota for it, later chunks must claim the same (None: not checked, and
        the first chunk's end is counted against the quota, and no ``claim`` file is kept).

        Raises:
            FileExistsError: a different chunk (another sha256) is held for this range, or the
                upload is being or was committed (its data file is sealed).
            ConflictError: the upload was started with another ``log_size``.
            StagingQuotaError: a new upload over a quota (busy: retry later).
            UploadSweptError: the upload was swept as abandoned while this chunk arrived.
        """
        directory = self.upload_dir(vehicle, log, log_sha256)
        span = (int(index) * int(chunk_size), len(data))
        digest = bytes.fromhex(sha256)
        with self._lock:
            upload = self._upload(directory)
        with upload.done:
            while span in upload.pending:
                upload.done.wait()
            if upload.gone:
                raise UploadSweptError(
                    f"{directory}: the upload was swept as abandoned; ask status and resend"
                )
            if log_size is not None and upload.claim is not None and upload.claim != log_size:
                raise ConflictError(
                    f"{directory}: the upload was started with log_size {upload.claim}, "
                    f"not {log_size}"
                )
            held = upload.durable.get(span)
            if held is not None:
                if held != digest:
                    raise FileExistsError(f"{directory}: {span} holds another chunk")
                return False
            if upload.sealed:
                raise FileExistsError(f"{directory}: the upload is being committed")
            upload.pending[span] = digest
        try:
            with upload.writing:
                if not (directory / JOURNAL).exists():
                    self._create(directory, vehicle, log_size, span[0] + span[1])
                    upload.claim = log_size
                self._write(directory, span[0], data)
            if self.group_commit:
                upload.data_barrier.commit(span)  # the bytes are durable: the record may go
                upload.journal_barrier.commit((span, digest))  # and now it is: ack it
            else:
                self._flush_data(directory, [span])
                self._flush_journal(directory, [(span, digest)])
        except BaseException:
            with upload.done:
                del upload.pending[span]
                upload.done.notify_all()
            raise
        with upload.done:
            del upload.pending[span]
            upload.durable[span] = digest
            upload.done.notify_all()
        if self.quota is not None:
            self.quota.wrote(directory, span[1])
        if self._hasher is not None and upload.prefix.add(*span, data):
            self._hash_queue.put(upload.prefix)
        return True

    def _create(self, directory: Path, vehicle: str, log_size: int | None, end: int) -> None:
        """Admit a new upload (quota) and create its files: claim, data, journal (last)."""
        if self.quota is not None:
            self.quota.admit(directory, vehicle, log_size if log_size is not None else end)
        try:
            directory.mkdir(parents=True, exist_ok=True)
            if log_size is not None:
                fd = os.open(directory / CLAIM, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                try:
                    _append_all(fd, _CLAIM.pack(log_size))
                    os.fsync(fd)
                finally:
                    os.close(fd)
            for path in (directory / DATA, directory / JOURNAL):
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT, 0o644))
            here = directory
            while here != self.root:  # the new names, up to the root, survive a power cut
                fsync_dir(here)
                here = here.parent
            fsync_dir(self.root)
        except BaseException:
            if self.quota is not None:
                self.quota.release(directory)
            raise

    def _write(self, directory: Path, offset: int, data: bytes) -> None:
        """Put a chunk's bytes at ``offset`` in the data file (not yet durable)."""
        data_path = directory / DATA
        try:
            fd = os.open(data_path, os.O_WRONLY)
        except PermissionError as err:  # made read-only by the store: it is an object now
            raise FileExistsError(f"{data_path} is already stored") from err
        try:
            if os.fstat(fd).st_nlink > 1:  # the store took it: never write into an object
                raise FileExistsError(f"{data_path} is already stored")
            _pwrite_all(fd, data, offset)
        finally:
            os.close(fd)

    def _flush_data(self, directory: Path, batch: list[Span]) -> None:
        """One ``fdatasync`` of the data file for every chunk written before it started."""
        fd = os.open(directory / DATA, os.O_WRONLY)
        try:
            self._fsync(fd)
        finally:
            os.close(fd)

    def _flush_journal(self, directory: Path, batch: list[Written]) -> None:
        """Append the records of chunks whose bytes are durable, in one write; one fsync."""
        records = b"".join(_record(span, digest) for span, digest in batch)
        jfd = os.open(directory / JOURNAL, os.O_WRONLY | os.O_APPEND)
        try:
            _append_all(jfd, records)  # whole records, or a tail torn only by a crash
            self._fsync(jfd)
        finally:
            os.close(jfd)

    def _retire(self, upload: _Upload) -> None:
        """Fold a dropped upload's flush counts into :attr:`stats`."""
        self.stats = self.stats.plus(_flushes(upload))

    def queued(self, vehicle: str, log: str, log_sha256: str) -> int:
        """Chunks of one upload written in place and waiting for a flush (either barrier)."""
        with self._lock:
            upload = self._uploads.get(self.upload_dir(vehicle, log, log_sha256))
        if upload is None:
            return 0
        return upload.data_barrier.queued + upload.journal_barrier.queued

    def flush_stats(self) -> Flushes:
        """Flushes of data and journal, and chunks made durable, by this process so far."""
        with self._lock:
            total = self.stats
            for upload in self._uploads.values():
                total = total.plus(_flushes(upload))
        return total

    def held(self, vehicle: str, log: str, log_sha256: str, chunk_size: int) -> list[int]:
        """The indexes of the chunks held for one upload with ``chunk_size``, sorted."""
        directory = self.upload_dir(vehicle, log, log_sha256)
        if not (directory / JOURNAL).exists():
            return []
        with self._lock:
            upload = self._upload(directory)
        with upload.done:
            spans = list(upload.durable)
        return sorted(offset // chunk_size for offset, _ in spans if offset % chunk_size == 0)

    def seal(self, vehicle: str, log: str, log_sha256: str) -> Sealed:
        """Stop chunk writes into an upload (waiting for those in flight); its data file.

        The caller holds the commit lock of the log; :meth:`unseal` undoes it on failure. The
        file is not hashed here: the store checks the sha256 as it takes the file.
        """
        directory = self.upload_dir(vehicle, log, log_sha256)
        with self._lock:
            upload = self._upload(directory)
        with upload.done:
            upload.sealed = True
            while upload.pending:
                upload.done.wait()
        path = directory / DATA
        return Sealed(path, path.stat().st_size)

    def log_sha256(self, vehicle: str, log: str, log_sha256: str, size: int) -> str | None:
        """The sha256 of the upload's first ``size`` bytes (its whole log once complete).

        Only the part the background hasher has not reached yet is hashed here. None when
        the held chunks do not cover ``[0, size)`` without a gap.
        """
        directory = self.upload_dir(vehicle, log, log_sha256)
        with self._lock:
            upload = self._upload(directory)
        with upload.done:
            spans = list(upload.durable)
        if self._hasher is None:  # hash it all now, from a fresh start
            end = 0
            for offset, length in sorted(spans):
                if offset > end:
                    break
                end = max(end, offset + length)
            return hash_file(directory / DATA, size) if end >= size else None
        for offset, length in spans:  # a chunk the hasher missed is added (idempotent)
            upload.prefix.add(offset, length)
        return upload.prefix.hexdigest(size)

    def unseal(self, vehicle: str, log: str, log_sha256: str) -> None:
        """Let chunks in again (a commit that failed before storing)."""
        directory = self.upload_dir(vehicle, log, log_sha256)
        with self._lock:
            upload = self._uploads.get(directory)
        if upload is not None:
            with upload.done:
                upload.sealed = False

    def iter_chunks(self, vehicle: str, log: str, log_sha256: str) -> Iterator[bytes]:
        """The bytes of the data file in order, a block at a time."""
        with self.data_path(vehicle, log, log_sha256).open("rb") as f:
            while block := f.read(BLOCK):
                yield block

    def _forget(self, directory: Path) -> None:
        with self._lock:
            upload = self._uploads.pop(directory, None)
            if upload is not None:
                self._retire(upload)
        if self.quota is not None:
            self.quota.release(directory)

    def remove_upload(self, vehicle: str, log: str, log_sha256: str) -> None:
        """Drop one upload, and the log's directory when nothing else is in it."""
        directory = self.upload_dir(vehicle, log, log_sha256)
        shutil.rmtree(directory, ignore_errors=True)
        self._forget(directory)
        with contextlib.suppress(OSError):
            directory.parent.rmdir()  # only when empty: another upload of the log may be there

    def sweep_abandoned(self, older_than_s: float, now: float | None = None) -> int:
        """Drop uploads no chunk arrived for in ``older_than_s`` seconds; how many.

        Safe while chunks and commits run: an upload with a chunk in flight or a commit at
        work is left alone.
        """
        cutoff = (time.time() if now is None else now) - older_than_s
        dropped = 0
        for directory in self._uploads_on_disk():
            try:
                newest = max(
                    [directory.stat().st_mtime, *(p.stat().st_mtime for p in directory.iterdir())]
                )
            except OSError:
                continue
            if newest < cutoff and self._drop_idle(directory):
                dropped += 1
        return dropped

    def _drop_idle(self, directory: Path) -> bool:
        """Remove an idle upload unless a chunk or a commit is at work on it; False if left."""
        tomb = directory.with_name(f".{directory.name}{_SWEPT}")
        with self._lock:  # no chunk can start on it meanwhile: the cache and the name change
            upload = self._uploads.get(directory)
            if upload is not None:
                with upload.done:
                    if upload.pending or upload.sealed:
                        return False
                    upload.gone = True  # a writer already holding it refuses its chunk
                    upload.durable.clear()
                self._retire(self._uploads.pop(directory))
            try:
                os.rename(directory, tomb)
            except OSError:
                return False
        shutil.rmtree(tomb, ignore_errors=True)
        if self.quota is not None:
            self.quota.release(directory)
        with contextlib.suppress(OSError):
            directory.parent.rmdir()
        return True

    def sweep_temporary(self) -> int:
        """Remove temporary files that a crash left behind (older layouts' too), and uploads
        a sweep had moved aside but not deleted yet; how many."""
        removed = 0
        for path in self.root.glob("*/*/*/.*"):
            with contextlib.suppress(OSError):
                path.unlink()
                removed += 1
        for path in self.root.glob(f"*/*/.*{_SWEPT}"):
            shutil.rmtree(path, ignore_errors=True)
            removed += 1
        return removed
