"""Write-once object store: one interface, a file backend (embedded) and an S3 backend (fleet).

``open_store(settings.store)`` gives the configured backend; keys come from the builders in
:mod:`shared.store.keys` (``log_key``, ``label_key``, ``model_key``, ...). See
:mod:`shared.store.base` for the contract every backend keeps.
"""

from shared.store.base import ObjectStore
from shared.store.errors import (
    BucketNotFoundError,
    ChecksumMismatchError,
    CorruptObjectError,
    InvalidKeyError,
    LocalFileError,
    ObjectExistsError,
    ObjectNotFoundError,
    StoreAccessError,
    StoreError,
    StoreUnavailableError,
)
from shared.store.factory import open_store
from shared.store.filesystem import FileStore
from shared.store.info import ObjectInfo
from shared.store.keys import (
    fed_key,
    label_key,
    log_key,
    model_key,
    model_manifest_key,
    quarantine_key,
    staged_chunk_key,
    staged_claim_key,
    staged_upload_prefix,
    staging_key,
    staging_prefix,
    validate_key,
)
from shared.store.s3 import S3Credentials, S3Store

__all__ = [
    "BucketNotFoundError",
    "ChecksumMismatchError",
    "CorruptObjectError",
    "FileStore",
    "InvalidKeyError",
    "LocalFileError",
    "ObjectExistsError",
    "ObjectInfo",
    "ObjectNotFoundError",
    "ObjectStore",
    "S3Credentials",
    "S3Store",
    "StoreAccessError",
    "StoreError",
    "StoreUnavailableError",
    "fed_key",
    "label_key",
    "log_key",
    "model_key",
    "model_manifest_key",
    "open_store",
    "quarantine_key",
    "staged_chunk_key",
    "staged_claim_key",
    "staged_upload_prefix",
    "staging_key",
    "staging_prefix",
    "validate_key",
]
