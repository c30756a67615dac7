"""The object-store interface that every backend implements, and the checks they share.

Contract, the same on every backend:

* **Write-once keys.** A put to a key that already holds an object raises
  :class:`ObjectExistsError` -- except when the existing object has the same sha256: then the put
  is an idempotent no-op that returns the existing object's info (its metadata and content type
  are the first writer's). Uploads are retried after timeouts and crashes, and a retry of a put
  that in fact succeeded must not fail. Of several concurrent writers of one key, exactly one
  wins; the others see the winner's object.
* **Checksums.** Every object carries the sha256 of its content. A put given ``sha256=`` stores
  nothing when the data hashes differently (:class:`ChecksumMismatchError`). Reads verify the
  content against the recorded sha256 unless told ``verify=False``.
* **Bounded memory.** :meth:`ObjectStore.put_stream`, :meth:`ObjectStore.put_file`,
  :meth:`ObjectStore.iter_chunks` and :meth:`ObjectStore.get_file` never hold a whole object in
  memory; only :meth:`ObjectStore.put_bytes` and :meth:`ObjectStore.get_bytes` do, by their nature.
* **No partial objects.** A put that fails (the data's generator raises, the network drops, the
  process dies) leaves no object under the key; leftovers of a crashed write are invisible and
  removed by :meth:`ObjectStore.sweep`.
* Keys are checked by :func:`shared.store.keys.validate_key`; listings are sorted by key.
"""

from __future__ import annotations

import hashlib
import os
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Final, Self

from shared.errors import InvalidInputError
from shared.files import atomic_writer
from shared.ids import validate_sha256
from shared.store.chunks import Chunk, check_digest, file_chunks, slices, verified
from shared.store.errors import LocalFileError, ObjectExistsError, StoreError
from shared.store.info import (
    DEFAULT_CONTENT_TYPE,
    ObjectInfo,
    check_content_type,
    check_metadata,
)
from shared.store.keys import validate_key

DEFAULT_CHUNK_SIZE: Final = 1 << 20


class ObjectStore(ABC):
    """Write-once objects under validated keys; see the module docstring for the contract."""

    # -- writing -------------------------------------------------------------------------------

    def put_bytes(
        self,
        key: str,
        data: Chunk,
        *,
        sha256: str | None = None,
        content_type: str | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> ObjectInfo:
        """Store ``data`` under ``key``.

        Args:
            key: the object's key.
            data: the whole content.
            sha256: the expected hex sha256; the put stores nothing when the data differs.
            content_type: a MIME type (default ``application/octet-stream``).
            metadata: the caller's own string metadata (see ``info.check_metadata``).

        Returns:
            The stored object, or the existing one when it has the same content.

        Raises:
            ObjectExistsError: the key holds different content.
            ChecksumMismatchError: ``sha256`` is not the data's.
        """
        validate_key(key)
        view = memoryview(data).cast("B")
        actual = hashlib.sha256(view).hexdigest()
        check_digest(key, _expected(sha256), actual)
        return self._put_stream(
            key,
            slices(view, DEFAULT_CHUNK_SIZE * 8),
            sha256=actual,
            size_hint=len(view),
            content_type=check_content_type(content_type, key) or DEFAULT_CONTENT_TYPE,
            metadata=check_metadata(metadata, key),
        )

    def put_stream(
        self,
        key: str,
        chunks: Iterable[bytes],
        *,
        sha256: str | None = None,
        size_hint: int | None = None,
        content_type: str | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> ObjectInfo:
        """Store the concatenation of ``chunks`` under ``key``, holding little of it in memory.

        If ``chunks`` raises, the put stores nothing and the error propagates unchanged. With
        ``sha256`` given, S3 streams the parts straight through; without it, an object larger than
        the multipart threshold is first spooled to a local temporary file, because S3 takes an
        object's metadata (its sha256) before its content.

        Args:
            key: the object's key.
            chunks: the content, in pieces of any size.
            sha256: the expected hex sha256 of the whole content.
            size_hint: the expected size, used to choose S3 part sizes (not checked).
            content_type: a MIME type (default ``application/octet-stream``).
            metadata: the caller's own string metadata.

        Returns:
            The stored object, or the existing one when it has the same content.
        """
        validate_key(key)
        return self._put_stream(
            key,
            chunks,
            sha256=_expected(sha256),
            size_hint=size_hint,
            content_type=check_content_type(content_type, key) or DEFAULT_CONTENT_TYPE,
            metadata=check_metadata(metadata, key),
        )

    def put_file(
        self,
        key: str,
        path: Path,
        *,
        sha256: str | None = None,
        content_type: str | None = None,
        metadata: Mapping[str, str] | None = None,
        take: bool = False,
        verified_sha256: str | None = None,
    ) -> ObjectInfo:
        """Store the content of the local file ``path`` under ``key`` (read in blocks).

        With ``take``, the caller gives the file up: it must never write to it again (the file
        store, on the same file system, makes it read-only and links it as the object instead of
        copying it; the content is still hashed and checked). Other backends copy as usual.

        ``verified_sha256`` (only with ``take``): the caller has itself hashed exactly the bytes
        of ``path`` it gives up, after its last write, and they hash to this. The file store
        then links the file without reading it again (the recorded sha256 is this one); a
        backend that copies (S3, or another file system) still hashes what it sends and checks
        it against this. With ``sha256`` as well, the two must agree.

        Raises:
            LocalFileError: ``path`` cannot be read.
            ChecksumMismatchError: ``sha256`` and ``verified_sha256`` differ (nothing stored),
                or the content is not ``sha256``.
            InvalidInputError: ``verified_sha256`` without ``take``.
        """
        validate_key(key)
        expected = _expected(sha256)
        trusted = _expected(verified_sha256)
        if trusted is not None:
            if not take:
                raise InvalidInputError(
                    f"object {key}: verified_sha256 is only for a file the caller gives up "
                    "(take=True)"
                )
            check_digest(key, expected, trusted)
            return self._take_file(
                key,
                Path(path),
                sha256=trusted,
                content_type=check_content_type(content_type, key) or DEFAULT_CONTENT_TYPE,
                metadata=check_metadata(metadata, key),
                verified=True,
            )
        put = self._take_file if take else self._put_file
        return put(
            key,
            Path(path),
            sha256=expected,
            content_type=check_content_type(content_type, key) or DEFAULT_CONTENT_TYPE,
            metadata=check_metadata(metadata, key),
        )

    @abstractmethod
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
        """Backend put of checked arguments."""

    def _put_file(
        self,
        key: str,
        path: Path,
        *,
        sha256: str | None,
        content_type: str,
        metadata: dict[str, str],
    ) -> ObjectInfo:
        """Backend put of a local file; by default streamed through :meth:`_put_stream`."""
        try:
            with path.open("rb") as stream:
                return self._put_stream(
                    key,
                    file_chunks(stream, DEFAULT_CHUNK_SIZE),
                    sha256=sha256,
                    size_hint=os.fstat(stream.fileno()).st_size,
                    content_type=content_type,
                    metadata=metadata,
                )
        except OSError as err:
            raise LocalFileError(f"cannot read {path} for object {key}: {err}") from err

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
        """Backend put of a file the caller gives up; by default a copy like :meth:`_put_file`.

        ``verified``: the caller hashed the file to ``sha256`` itself (a backend that does not
        re-read the file may trust it; the default copy checks it as it reads).
        """
        return self._put_file(
            key, path, sha256=sha256, content_type=content_type, metadata=metadata
        )

    def _existing(self, key: str, sha256: str) -> ObjectInfo:
        """The idempotent answer to a put that found ``key`` taken: the same content, or refuse."""
        info = self.head(key)
        if info is None:
            raise StoreError(f"object {key} was deleted while being written; retry the put")
        if info.sha256 != sha256:
            raise ObjectExistsError(
                f"object {key} already exists with sha256 {info.sha256}; keys are write-once, "
                f"refusing to store different content (sha256 {sha256})"
            )
        return info

    @abstractmethod
    def copy(self, src_key: str, dst_key: str) -> ObjectInfo:
        """Copy an object to a new key (write-once applies to ``dst_key``); return the copy.

        Raises:
            ObjectNotFoundError: ``src_key`` holds no object.
            ObjectExistsError: ``dst_key`` holds different content.
        """

    @abstractmethod
    def delete(self, key: str) -> None:
        """Remove an object (retention and quarantine tools only; keys are otherwise permanent).

        Not safe against a concurrent put of the same key.

        Raises:
            ObjectNotFoundError: ``key`` holds no object.
        """

    # -- reading -------------------------------------------------------------------------------

    @abstractmethod
    def head(self, key: str) -> ObjectInfo | None:
        """The info of the complete object under ``key``, or None."""

    def exists(self, key: str) -> bool:
        """Whether a complete object is stored under ``key``."""
        return self.head(key) is not None

    def iter_chunks(
        self, key: str, chunk_size: int = DEFAULT_CHUNK_SIZE, *, verify: bool = True
    ) -> Iterator[bytes]:
        """Stream an object's content in chunks of at most ``chunk_size`` bytes.

        A missing object raises :class:`ObjectNotFoundError` at the call, not at the first chunk.
        With ``verify``, the iterator raises :class:`ChecksumMismatchError` after the last chunk
        when the content is not what was stored.
        """
        return self.open_chunks(key, chunk_size, verify=verify)[1]

    def open_chunks(
        self, key: str, chunk_size: int = DEFAULT_CHUNK_SIZE, *, verify: bool = True
    ) -> tuple[ObjectInfo, Iterator[bytes]]:
        """Like :meth:`iter_chunks`, also returning the object's info (read in the same call)."""
        validate_key(key)
        if chunk_size < 1:
            raise InvalidInputError(f"chunk_size must be positive, not {chunk_size}")
        info, chunks = self._open(key, chunk_size)
        return info, (verified(key, chunks, info) if verify else chunks)

    @abstractmethod
    def _open(self, key: str, chunk_size: int) -> tuple[ObjectInfo, Iterator[bytes]]:
        """Open a checked key for reading, or raise ObjectNotFoundError."""

    def get_bytes(self, key: str, *, verify: bool = True) -> bytes:
        """An object's whole content.

        Raises:
            ObjectNotFoundError: no object under ``key``.
            ChecksumMismatchError: ``verify`` and the content is corrupt.
        """
        return b"".join(self.iter_chunks(key, DEFAULT_CHUNK_SIZE * 8, verify=verify))

    def get_file(self, key: str, path: Path, *, verify: bool = True) -> ObjectInfo:
        """Write an object to the local file ``path`` atomically and durably (:mod:`shared.files`).

        On any failure ``path`` is left as it was.

        Raises:
            ObjectNotFoundError: no object under ``key``.
            ChecksumMismatchError: ``verify`` and the content is corrupt.
            LocalFileError: ``path`` cannot be written.
        """
        path = Path(path)
        info, chunks = self.open_chunks(key, verify=verify)
        try:
            with atomic_writer(path) as out:
                for chunk in chunks:
                    out.write(chunk)
        except OSError as err:
            raise LocalFileError(f"cannot write object {key} to {path}: {err}") from err
        finally:
            close = getattr(chunks, "close", None)
            if close is not None:
                close()
        return info

    @abstractmethod
    def list_keys(self, prefix: str = "") -> Iterator[str]:
        """Keys of complete objects that start with ``prefix`` (a string prefix), sorted."""

    def list(self, prefix: str = "") -> Iterator[ObjectInfo]:
        """Infos of complete objects whose keys start with ``prefix``, sorted by key.

        On S3 this costs one HEAD per object; use :meth:`list_keys` when keys are enough.
        """
        for key in self.list_keys(prefix):
            info = self.head(key)
            if info is not None:  # deleted since it was listed
                yield info

    # -- operations ----------------------------------------------------------------------------

    @abstractmethod
    def check(self) -> None:
        """Make sure the backend is usable (root or bucket exists, or is created as configured).

        Raises:
            StoreUnavailableError: the backend cannot be reached.
            BucketNotFoundError: the S3 bucket is missing and may not be created.
        """

    @abstractmethod
    def sweep(self, older_than_s: float = 3600.0) -> int:
        """Clean up after writers that crashed more than ``older_than_s`` ago; return the count.

        Removes temporary files and aborts incomplete multipart uploads. Writes still in flight
        are newer than any sensible ``older_than_s`` and are left alone.
        """

    def close(self) -> None:
        """Release connections (a no-op where there are none)."""
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _expected(sha256: str | None) -> str | None:
    return None if sha256 is None else validate_sha256(sha256)
