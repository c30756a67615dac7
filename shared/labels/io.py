"""Reading and writing label shards (``.npz``, no pickle; written atomically)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared.files import atomic_writer
from shared.labels.errors import LabelShardError
from shared.labels.shard import HEADER_KEYS, REQUIRED_KEYS, SCHEMA_VERSION, LabelShard

SUFFIX = ".labels.npz"


def shard_path(log_path: Path | str) -> Path:
    """Where the shard of a log sits beside it: ``<dir>/<log>.labels.npz`` for ``<log>.mcap``."""
    p = Path(log_path)
    return p.with_name(p.name.removesuffix(".mcap") + SUFFIX)


def write_shard(path: Path | str, shard: LabelShard) -> Path:
    """Write ``shard`` to ``path`` atomically and durably (:mod:`shared.files`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_writer(path) as f:
        np.savez_compressed(f, allow_pickle=False, **shard.to_arrays())
    return path


def read_shard(path: Path | str) -> LabelShard:
    """Read and check a shard.

    Raises:
        LabelShardError: no such file, not an ``.npz``, another schema version, missing keys,
            inconsistent lengths or offsets, wrong dtypes, or NaNs where none may be.
    """
    path = Path(path)
    if not path.is_file():
        raise LabelShardError(f"{path}: no such label shard")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays: dict[str, NDArray[Any]] = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise LabelShardError(f"{path}: not a readable .npz label shard: {err}") from err
    version = arrays.get("schema_version")
    found = None if version is None else np.asarray(version).ravel().tolist()
    if found is None or len(found) != 1 or found[0] != SCHEMA_VERSION:
        raise LabelShardError(f"{path}: label shard schema_version {found} is not {SCHEMA_VERSION}")
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise LabelShardError(f"{path}: label shard is missing keys {missing}")
    header = {k: str(arrays[k]) for k in HEADER_KEYS}
    skip = {"schema_version", "flag_names", *HEADER_KEYS}
    body = {k: v for k, v in arrays.items() if k not in skip}
    return LabelShard(**header, arrays=body, source=str(path))
