"""Objects as files under a root directory: the embedded backend.

Layout, for the key ``logs/v1/l1.mcap``::

    ROOT/logs/v1/l1.mcap               the content (a read-only file)
    ROOT/logs/v1/.l1.mcap.meta         its metadata: the JSON record of its ObjectInfo
    ROOT/logs/v1/.l1.mcap.RANDOM.tmp   content being written
    ROOT/logs/v1/.l1.mcap.RANDOM.mtmp  metadata being written

No key segment starts with ``.``, so these names never collide with an object.

A put writes the content to a temporary file in the key's directory, fsyncs it and checks its
sha256; writes the metadata to a second temporary file and fsyncs it; then publishes the content
with ``os.link``, which fails when the name exists, so of any number of concurrent writers, in
any processes, exactly one wins and the others compare contents (idempotent no-op or
ObjectExistsError). The winner then links the metadata and fsyncs the directory.

An object is visible (head, get, list) only when both files are in place, and each is complete
before it is linked, so a crash leaves either nothing visible or a complete object. A crash
between the two links leaves content without metadata: invisible, yet complete and verified, so
the next put of the key, or :meth:`FileStore.sweep`, computes its metadata again. Temporary files
of a crashed write are ignored and removed by ``sweep``. A file placed under the root by hand
(with no metadata) is adopted the same way.

``put_file(..., take=True)`` on the store's own file system links the caller's file to the
temporary name instead of copying it (made read-only, fsynced and hashed, then published the
same way), so a log staged on the same disk is stored without writing its bytes again; with
``verified_sha256`` (the caller hashed exactly those bytes itself) it is not read again either.

Needs a local POSIX file system with hard links (ext4, xfs, btrfs, tmpfs).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import stat
import time
from collections.abc import Iterable, Iterator
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import BinaryIO, Final

from shared.errors import InvalidInputError
from shared.files import fsync_dir, temp_name
from shared.store.base import ObjectStore
from shared.store.chunks import Chunk, Tally, check_digest, file_chunks
from shared.store.errors import (
    CorruptObjectError,
    InvalidKeyError,
    LocalFileError,
    ObjectNotFoundError,
    StoreError,
    StoreUnavailableError,
)
from shared.store.info import DEFAULT_CONTENT_TYPE, ObjectInfo
from shared.store.keys import validate_key, validate_prefix

_READ_ONLY: Final = stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH
_TEMP_SUFFIXES: Final = (".tmp", ".mtmp")
_META_SUFFIX: Final = ".meta"


class FileStore(ObjectStore):
    """Write-once objects as files under ``root`` (created on first use)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root).expanduser().absolute()

    def __str__(self) -> str:
        return f"file store {self.root}"

    def __repr__(self) -> str:
        return f"FileStore({str(self.root)!r})"

    # -- paths ---------------------------------------------------------------------------------

    def _paths(self, key: str) -> tuple[Path, Path]:
        data = self.root / key
        return data, data.with_name(f".{data.name}{_META_SUFFIX}")

    def _ensure_dir(self, key: str, directory: Path) -> None:
        if directory.is_dir():
            return
        missing = []
        here = directory
        while not here.exists():
            missing.append(here)
            here = here.parent
        if not here.is_dir():
            raise self._conflict(key, here)
        try:
            for path in reversed(missing):
                try:
                    path.mkdir()
                except FileExistsError:
                    if not path.is_dir():
                        raise self._conflict(key, path) from None
                fsync_dir(path.parent)
        except NotADirectoryError as err:
            raise self._conflict(key, directory) from err
        except OSError as err:
            raise StoreError(f"cannot create {directory} for object {key}: {err}") from err

    def _conflict(self, key: str, path: Path) -> InvalidKeyError:
        taken = path.relative_to(self.root).as_posix() if path.is_relative_to(self.root) else path
        return InvalidKeyError(
            f"object key {key} cannot be stored in {self}: {taken} is an object or not a "
            "directory, and on the file backend a key cannot extend another object's key"
        )

    def _temp(self, key: str, path: Path, suffix: str) -> tuple[Path, BinaryIO]:
        for attempt in range(3):
            self._ensure_dir(key, path.parent)
            tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}{suffix}")
            try:
                return tmp, tmp.open("xb")
            except FileNotFoundError as err:  # a sweep removed the empty directory meanwhile
                if attempt == 2:
                    raise StoreError(f"cannot create {tmp} for object {key}: {err}") from err
            except OSError as err:
                raise StoreError(f"cannot create {tmp} for object {key}: {err}") from err
        raise AssertionError("unreachable")

    # -- writing -------------------------------------------------------------------------------

    def _put_stream(
        self,
        key: str,
        chunks: Iterable[Chunk],
        *,
        sha256: str | None,
        size_hint: int | None,
        content_type: str,
        metadata: dict[str, str],
    ) -> ObjectInfo:
        data_path, _ = self._paths(key)
        tmp, stream = self._temp(key, data_path, ".tmp")
        tally = Tally()
        try:
            with stream:
                for chunk in chunks:  # an error of the caller's iterator propagates unchanged
                    tally.update(chunk)
                    _write(stream, chunk, tmp, key)
                _sync(stream, tmp, key)
            _make_read_only(tmp, key)
            return self._publish_checked(tmp, key, tally, sha256, content_type, metadata)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def _take_file(
        self,
        key: str,
        path: Path,
        *,
        sha256: str | None,
        content_type: str,
        metadata: dict[str, str],
        verified: bool = False,
    ) -> ObjectInfo:
        """Take a file the caller gives up by hard link when it is on the store's file system.

        The file is linked to a temporary name beside the key, made read-only, fsynced and
        hashed (the checksum is checked as for any put), then published like any put, so the
        write-once and crash guarantees are those of :meth:`_put_stream`; no byte is copied.
        With ``verified`` (the caller hashed exactly these bytes to ``sha256``), the linked
        file is not read again: its size is its length, its sha256 the caller's. Elsewhere
        (another file system, no hard links) it is copied, and hashed as it is copied.
        """
        data_path, _ = self._paths(key)
        copy = lambda: self._put_file(  # noqa: E731
            key, path, sha256=sha256, content_type=content_type, metadata=metadata
        )
        try:
            source = path.stat()
        except OSError as err:
            raise LocalFileError(f"cannot read {path} for object {key}: {err}") from err
        if not stat.S_ISREG(source.st_mode):
            return copy()
        self._ensure_dir(key, data_path.parent)
        tmp = temp_name(data_path)
        try:
            os.link(path, tmp, follow_symlinks=False)
        except FileNotFoundError as err:
            raise LocalFileError(f"cannot read {path} for object {key}: {err}") from err
        except OSError:  # another file system (EXDEV), or no hard links here
            return copy()
        try:
            _make_read_only(tmp, key)
            tally = Tally()
            try:
                with tmp.open("rb") as stream:
                    if verified and sha256 is not None:
                        tally = Tally.trusted(os.fstat(stream.fileno()).st_size, sha256)
                    else:
                        for block in file_chunks(stream, 1 << 20):
                            tally.update(block)
                    os.fsync(stream.fileno())
            except OSError as err:
                raise StoreError(f"cannot read {tmp} for object {key}: {err}") from err
            return self._publish_checked(tmp, key, tally, sha256, content_type, metadata)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def _publish_checked(
        self,
        content: Path,
        key: str,
        tally: Tally,
        sha256: str | None,
        content_type: str,
        metadata: dict[str, str],
    ) -> ObjectInfo:
        """Check the finished temp file's digest against ``sha256``, then publish it."""
        actual = tally.hexdigest()
        check_digest(key, sha256, actual)
        info = ObjectInfo(
            key=key,
            size=tally.size,
            sha256=actual,
            created=datetime.now(UTC),
            content_type=content_type,
            metadata=metadata,
        )
        return self._publish(content, info)

    def _publish(self, content: Path, info: ObjectInfo) -> ObjectInfo:
        """Link finished ``content`` under ``info.key``, then its metadata; or resolve a clash."""
        data_path, meta_path = self._paths(info.key)
        meta_tmp = self._write_meta_temp(info)
        try:
            try:
                os.link(content, data_path)
            except FileExistsError:
                if data_path.is_dir():
                    raise self._conflict(info.key, data_path) from None
                return self._existing(info.key, info.sha256)
            except FileNotFoundError as err:  # a sweep removed it, or a copy's source went
                raise StoreError(
                    f"cannot publish object {info.key} in {self}: {content} vanished; retry"
                ) from err
            except OSError as err:
                raise StoreError(f"cannot publish object {info.key} in {self}: {err}") from err
            try:
                fsync_dir(data_path.parent)
                try:
                    os.link(meta_tmp, meta_path)
                except FileExistsError:
                    self._settle_metadata(info, meta_tmp, meta_path)
                fsync_dir(data_path.parent)
            except OSError as err:
                raise StoreError(f"cannot publish metadata of {info.key}: {err}") from err
        finally:
            with contextlib.suppress(FileNotFoundError):
                meta_tmp.unlink()
        return self._load(info.key) or info

    def _settle_metadata(self, info: ObjectInfo, meta_tmp: Path, meta_path: Path) -> None:
        # We own the content just linked, yet metadata exists: either a concurrent put of the same
        # content recomputed it (keep it), or it is left from a delete that crashed before
        # removing it (stale: replace it).
        try:
            existing = json.loads(meta_path.read_bytes())
        except (OSError, ValueError):
            existing = None
        if not isinstance(existing, dict) or existing.get("sha256") != info.sha256:
            os.replace(meta_tmp, meta_path)

    def _write_meta_temp(self, info: ObjectInfo) -> Path:
        _, meta_path = self._paths(info.key)
        tmp, stream = self._temp(info.key, meta_path, ".mtmp")
        try:
            with stream:
                _write(stream, json.dumps(info.to_record(), sort_keys=True).encode(), tmp, info.key)
                _sync(stream, tmp, info.key)
            _make_read_only(tmp, info.key)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise
        return tmp

    def _existing(self, key: str, sha256: str) -> ObjectInfo:
        if self._load(key) is None:
            self._repair(key)
        return super()._existing(key, sha256)

    def _repair(self, key: str) -> bool:
        """Recompute the metadata of content left without it; False when there is no content."""
        data_path, meta_path = self._paths(key)
        tally = Tally()
        try:
            with data_path.open("rb") as stream:
                mtime = os.fstat(stream.fileno()).st_mtime
                for block in file_chunks(stream, 1 << 20):
                    tally.update(block)
        except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
            return False
        except OSError as err:
            raise StoreError(f"cannot read {data_path} to repair object {key}: {err}") from err
        info = ObjectInfo(
            key=key,
            size=tally.size,
            sha256=tally.hexdigest(),
            created=datetime.fromtimestamp(mtime, UTC),
            content_type=DEFAULT_CONTENT_TYPE,
        )
        meta_tmp = self._write_meta_temp(info)
        try:
            with contextlib.suppress(FileExistsError):  # the writer itself got there first
                os.link(meta_tmp, meta_path)
            fsync_dir(data_path.parent)
        except OSError as err:
            raise StoreError(f"cannot write metadata of {key}: {err}") from err
        finally:
            with contextlib.suppress(FileNotFoundError):
                meta_tmp.unlink()
        return True

    def copy(self, src_key: str, dst_key: str) -> ObjectInfo:
        """Copy by hard link (objects are immutable, so sharing the content is safe)."""
        validate_key(src_key)
        validate_key(dst_key)
        info = self.head(src_key)
        if info is None:
            raise ObjectNotFoundError(f"no object {src_key} in {self} to copy to {dst_key}")
        src_path, _ = self._paths(src_key)
        dst_path, _ = self._paths(dst_key)
        self._ensure_dir(dst_key, dst_path.parent)
        return self._publish(src_path, replace(info, key=dst_key, created=datetime.now(UTC)))

    def delete(self, key: str) -> None:
        """Remove the content, then the metadata (a crash between leaves an invisible orphan)."""
        validate_key(key)
        data_path, meta_path = self._paths(key)
        if not data_path.is_file() and not meta_path.exists():
            raise ObjectNotFoundError(f"no object {key} in {self} to delete")
        try:
            with contextlib.suppress(FileNotFoundError):
                data_path.unlink()
            with contextlib.suppress(FileNotFoundError):
                meta_path.unlink()
            fsync_dir(data_path.parent)
        except OSError as err:
            raise StoreError(f"cannot delete object {key} in {self}: {err}") from err

    # -- reading -------------------------------------------------------------------------------

    def _load(self, key: str) -> ObjectInfo | None:
        data_path, meta_path = self._paths(key)
        try:
            raw = meta_path.read_bytes()
            size = data_path.stat().st_size
        except (FileNotFoundError, NotADirectoryError):
            return None
        except OSError as err:
            raise StoreError(f"cannot read object {key} in {self}: {err}") from err
        try:
            info = ObjectInfo.from_record(json.loads(raw))
        except (ValueError, KeyError, TypeError, InvalidInputError) as err:
            raise CorruptObjectError(f"object {key} in {self}: bad metadata {meta_path}") from err
        if info.key != key or info.size != size:
            raise CorruptObjectError(
                f"object {key} in {self}: metadata {meta_path} records key {info.key} of "
                f"{info.size} bytes, the content has {size} bytes"
            )
        return info

    def head(self, key: str) -> ObjectInfo | None:
        validate_key(key)
        return self._load(key)

    def _open(self, key: str, chunk_size: int) -> tuple[ObjectInfo, Iterator[bytes]]:
        info = self._load(key)
        if info is None:
            raise ObjectNotFoundError(f"no object {key} in {self}")
        data_path, _ = self._paths(key)
        try:
            stream = data_path.open("rb")
        except FileNotFoundError as err:  # deleted since its metadata was read
            raise ObjectNotFoundError(f"no object {key} in {self}") from err
        except OSError as err:
            raise StoreError(f"cannot read object {key} in {self}: {err}") from err
        return info, _read(stream, chunk_size, key)

    def list_keys(self, prefix: str = "") -> Iterator[str]:
        validate_prefix(prefix)
        directory, _, start = prefix.rpartition("/")
        base = f"{directory}/" if directory else ""
        return self._walk(self.root / directory if directory else self.root, base, start)

    def _walk(self, directory: Path, base: str, start: str) -> Iterator[str]:
        try:
            entries = list(os.scandir(directory))
        except (FileNotFoundError, NotADirectoryError):
            return
        except OSError as err:
            raise StoreError(f"cannot list {directory} in {self}: {err}") from err
        names = {entry.name for entry in entries}
        # A directory's keys all continue with '/', so sorting it as 'name/' puts it exactly where
        # its keys fall in plain string order (e.g. 'a-b' < 'a/c' as '-' < '/').
        order = []
        for entry in entries:
            if entry.name.startswith(".") or not entry.name.startswith(start):
                continue
            is_dir = entry.is_dir(follow_symlinks=False)
            order.append((entry.name + "/" if is_dir else entry.name, entry.name, is_dir))
        for _, name, is_dir in sorted(order):
            if is_dir:
                yield from self._walk(directory / name, f"{base}{name}/", "")
            elif f".{name}{_META_SUFFIX}" in names:
                yield base + name

    # -- operations ----------------------------------------------------------------------------

    def check(self) -> None:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".check.{secrets.token_hex(8)}.tmp"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as err:
            raise StoreUnavailableError(f"{self}: root is not a writable directory: {err}") from err

    def sweep(self, older_than_s: float = 3600.0) -> int:
        """Remove old temporary files and orphan metadata; recompute missing metadata."""
        cutoff = time.time() - older_than_s
        count = 0
        for dirpath, _, filenames in os.walk(self.root, topdown=False):
            here = Path(dirpath)
            names = set(filenames)
            for name in filenames:
                path = here / name
                try:
                    if path.lstat().st_mtime >= cutoff:
                        continue
                    if name.startswith("."):
                        orphan = name.endswith(_META_SUFFIX) and name[1:-5] not in names
                        if name.endswith(_TEMP_SUFFIXES) or orphan:
                            path.unlink()
                            count += 1
                    elif f".{name}{_META_SUFFIX}" not in names:
                        key = path.relative_to(self.root).as_posix()
                        with contextlib.suppress(InvalidKeyError):
                            count += self._repair(validate_key(key))
                except FileNotFoundError:
                    continue
                except OSError as err:
                    raise StoreError(f"cannot sweep {path} in {self}: {err}") from err
            if here != self.root and not any(here.iterdir()):
                with contextlib.suppress(OSError):  # not empty any more, or removed already
                    here.rmdir()
        return count


def _write(stream: BinaryIO, chunk: Chunk, path: Path, key: str) -> None:
    try:
        stream.write(chunk)
    except OSError as err:
        raise StoreError(f"cannot write {path} for object {key}: {err}") from err


def _sync(stream: BinaryIO, path: Path, key: str) -> None:
    try:
        stream.flush()
        os.fsync(stream.fileno())
    except OSError as err:
        raise StoreError(f"cannot write {path} for object {key}: {err}") from err


def _make_read_only(path: Path, key: str) -> None:
    try:
        os.chmod(path, _READ_ONLY)
    except OSError as err:
        raise StoreError(f"cannot write {path} for object {key}: {err}") from err


def _read(stream: BinaryIO, chunk_size: int, key: str) -> Iterator[bytes]:
    with stream:
        try:
            yield from file_chunks(stream, chunk_size)
        except OSError as err:
            raise StoreError(f"cannot read object {key}: {err}") from err
