"""Fixtures every suite may use: the real servers the tests run against, on loopback.

One PostgreSQL server and one S3-compatible (moto) server per test process (so per xdist
worker), each started on first use and stopped at the end of the session; ``catalog_url`` runs
a test on each catalog backend.
"""

from __future__ import annotations

import os

# Two xdist workers share two cores: one math thread each avoids oversubscription (torch,
# OpenBLAS and OpenCV read these before their first import, which comes after this file).
for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import threading
import uuid
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from shared.config import MiB, StoreSettings
from tests.servers.postgres import (
    PostgresServer,
    PostgresUnavailableError,
    skip_requested,
    start_postgres,
)
from tests.servers.s3 import S3Server, running_s3_server
from tests.system_parts import part_missing

# Small enough that a 12 MiB object is a 3-part multipart upload.
TEST_PART_SIZE = 5 * MiB


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """One PostgreSQL server per test process (per xdist worker), started on first use."""
    if skip_requested():
        part_missing("VISC_TEST_SKIP_POSTGRES=1: PostgreSQL tests skipped on request")
    try:
        server = start_postgres()
    except PostgresUnavailableError as err:
        pytest.fail(f"PostgreSQL is needed for these tests: {err}", pytrace=False)
    yield server
    server.stop()


@pytest.fixture
def postgres_url(postgres_server: PostgresServer) -> str:
    """The URL of a new, empty database, so tests never see each other's rows."""
    return postgres_server.create_database()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def catalog_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh catalog URL on each backend in turn: a SQLite file in ``tmp_path``, PostgreSQL."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'catalog.sqlite'}"
    url: str = request.getfixturevalue("postgres_url")
    return url


@pytest.fixture(scope="session")
def s3_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[S3Server]:
    """A moto S3 server on loopback, one per test session (so one per xdist worker)."""
    with running_s3_server(tmp_path_factory.mktemp("s3-server")) as server:
        yield server


@pytest.fixture
def s3_settings(s3_server: S3Server) -> Callable[..., StoreSettings]:
    """Make S3 store settings on the test server, with a fresh bucket for each test."""
    bucket = f"visc-test-{uuid.uuid4().hex[:16]}"

    def make(**overrides: Any) -> StoreSettings:
        values: dict[str, Any] = {
            "multipart_threshold": TEST_PART_SIZE,
            "part_size": TEST_PART_SIZE,
        }
        values.update(overrides)
        return s3_server.settings(bucket, **values)

    return make


@pytest.fixture(scope="session")
def worker_id(request: pytest.FixtureRequest) -> str:
    """This process's xdist worker name ("gw0", ...), or "master" without xdist.

    The same value as pytest-xdist's own fixture, defined here so that files whose fixtures
    share work between workers also run under ``-p no:xdist``.
    """
    workerinput: dict[str, Any] = getattr(request.config, "workerinput", {})
    return str(workerinput.get("workerid", "master"))


@pytest.fixture(autouse=True)
def _main_thread_niceness() -> Iterator[None]:
    """Give the worker's main thread back the niceness it had before each test.

    A command run in-process lowers its own thread's priority as it would its process's
    (``visc edge label`` adds ``edge.labelling.nice``, 10, each run): without this, the worker
    and every process it starts afterwards (ingest replicas, routers: a child inherits the
    thread's niceness) ran the rest of the suite at niceness 19, starved by the other worker.
    """
    tid = threading.get_native_id()
    before = os.getpriority(os.PRIO_PROCESS, tid)
    yield
    if os.getpriority(os.PRIO_PROCESS, tid) != before:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, before)
        except PermissionError:  # lowering niceness needs CAP_SYS_NICE (root in CI)
            warnings.warn("a test raised the main thread's niceness; it stays", stacklevel=1)
