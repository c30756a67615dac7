"""Test inputs built once per test session, even under xdist."""

from __future__ import annotations

import fcntl
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest


def built_once(
    tmp_path_factory: pytest.TempPathFactory,
    worker_id: str,
    name: str,
    build: Callable[[Path], None],
) -> Path:
    """The folder ``name`` filled by ``build`` once per session: the first xdist worker builds it
    under a lock in the session's shared temp folder, the others wait for it and reuse it. A build
    cut short is redone from an empty folder."""
    base = tmp_path_factory.getbasetemp()
    root = (base if worker_id == "master" else base.parent) / name
    root.mkdir(exist_ok=True)
    work = root / "work"
    with (root / "lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / "ready").exists():
            shutil.rmtree(work, ignore_errors=True)
            work.mkdir()
            build(work)
            (root / "ready").touch()
    return work
