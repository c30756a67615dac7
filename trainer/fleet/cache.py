"""A bounded local cache of stored objects (logs, label shards), checked by sha256.

Objects live under ``ROOT/objects/<sha256>`` (content-addressed: one copy however many keys or
rounds use it). Every use re-hashes the cached file; a file that is not its sha256 any more (a
bad disk, a hand edit) is fetched again. Fetches go through :meth:`ObjectStore.get_file`, which
writes atomically (:mod:`shared.files`) and checks the store's own hash. The cache holds at most
``max_bytes``: before a fetch, the least recently used files not needed by the current round are
removed; a round whose own files do not fit is refused.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from shared.files import sweep_temporaries
from shared.ids import sha256_file, validate_sha256
from shared.store import ObjectStore
from shared.store.errors import ObjectNotFoundError
from trainer.fleet.errors import CacheIntegrityError, FleetSettingsError


class ObjectCache:
    """Stored objects as local files, at most ``max_bytes`` of them, least recently used out."""

    def __init__(self, root: Path, store: ObjectStore, max_bytes: int) -> None:
        """Cache under ``root`` (created); temporaries of cut-short fetches are swept."""
        if max_bytes < 1:
            raise FleetSettingsError(f"cache {root}: max_bytes must be positive, not {max_bytes}")
        self.objects = Path(root) / "objects"
        self.objects.mkdir(parents=True, exist_ok=True)
        sweep_temporaries(self.objects, older_than_s=3600.0)
        self.store = store
        self.max_bytes = max_bytes
        self.pinned: set[Path] = set()
        self.fetched = 0  # objects fetched from the store (misses and refetches)

    def size(self) -> int:
        """Bytes the cache holds now."""
        return sum(p.stat().st_size for p in self._files())

    def get(self, key: str, sha256: str | None = None) -> Path:
        """The local file of ``key``, whose content is ``sha256`` (default: the store's hash).

        The file stays pinned (never evicted) until :meth:`release`.

        Raises:
            ObjectNotFoundError: nothing stored under ``key``.
            CacheIntegrityError: the stored object is not ``sha256``.
            FleetSettingsError: the pinned files and this one exceed ``max_bytes``.
        """
        info = self.store.head(key)
        if info is None:
            raise ObjectNotFoundError(f"fleet cache: no object {key} in the store")
        expected = validate_sha256(sha256 or info.sha256)
        if info.sha256 != expected:
            raise CacheIntegrityError(
                f"fleet cache: stored {key} is sha256 {info.sha256}, the catalog says {expected}"
            )
        path = self.objects / expected
        if path.exists() and sha256_file(path) == expected:
            os.utime(path)  # most recently used
        else:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
            self._make_room(info.size)
            self.store.get_file(key, path)  # atomic, checked against the store's sha256
            self.fetched += 1
        self.pinned.add(path)
        return path

    def release(self) -> None:
        """Unpin every file (the round is over); they stay cached until evicted."""
        self.pinned.clear()

    def _files(self) -> list[Path]:
        return [p for p in self.objects.iterdir() if p.is_file() and not p.name.startswith(".")]

    def _make_room(self, size: int) -> None:
        files = self._files()
        used = sum(p.stat().st_size for p in files)
        pinned = sum(p.stat().st_size for p in files if p in self.pinned)
        if pinned + size > self.max_bytes:
            raise FleetSettingsError(
                f"fleet cache {self.objects}: the round needs more than its cap of "
                f"{self.max_bytes} bytes (trainer.fleet.cache_max_bytes)"
            )
        for path in sorted(files, key=lambda p: p.stat().st_mtime_ns):
            if used + size <= self.max_bytes:
                break
            if path in self.pinned:
                continue
            used -= path.stat().st_size
            path.unlink()
