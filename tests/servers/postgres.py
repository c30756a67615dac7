"""A real, throw-away PostgreSQL server for the tests.

``VISC_TEST_POSTGRES_URL`` (a superuser or CREATEDB role's URL) points the tests at a server
that is already running. Otherwise :func:`start_postgres` finds PostgreSQL's binaries (Debian's
``/usr/lib/postgresql/*/bin`` or ``PATH``), ``initdb``s a cluster in a temporary directory and
starts it on a free loopback port with its unix socket in that directory and durability off
(``fsync=off``: it is thrown away). PostgreSQL refuses to run as root, so when the tests run as
root the directory is given to the ``postgres`` system user and the binaries run as that user.

When no server can be found or started, :class:`PostgresUnavailableError` says why and what to do:
the suite must really test PostgreSQL, so the fixtures fail rather than skip, unless
``VISC_TEST_SKIP_POSTGRES=1`` asks to skip (never under ``CI=true``: tests/system_parts.py).
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import psycopg

from shared.config import environment_flag

SYSTEM_USER = "postgres"
SUPERUSER = "postgres"
START_TIMEOUT_S = 60
SERVER_OPTIONS = (
    "-c listen_addresses=127.0.0.1 -c fsync=off -c synchronous_commit=off "
    "-c full_page_writes=off -c max_connections=200"
)
HINT = (
    "install PostgreSQL (Debian: apt-get install postgresql, or `make sysdeps`), point "
    "VISC_TEST_POSTGRES_URL at a server, or set VISC_TEST_SKIP_POSTGRES=1 to skip these tests"
)


class PostgresUnavailableError(RuntimeError):
    """No PostgreSQL server could be found or started for the tests."""


def skip_requested() -> bool:
    """True when ``VISC_TEST_SKIP_POSTGRES=1`` asks to skip the PostgreSQL tests."""
    return environment_flag("TEST_SKIP_POSTGRES") == "1"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listened on a moment ago (also a closed port)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def with_database(url: str, database: str) -> str:
    """``url`` naming ``database`` instead of its own."""
    parts = urlsplit(url)
    return urlunsplit((parts.scheme, parts.netloc, f"/{database}", parts.query, parts.fragment))


@dataclass
class PostgresServer:
    """A running server; :meth:`create_database` gives each test a database of its own."""

    admin_url: str
    data_dir: Path | None = None  # set when this process started the server
    bin_dir: Path | None = None
    _created: list[str] = field(default_factory=list)

    def create_database(self, prefix: str = "visc_test") -> str:
        """Create an empty database and return its URL."""
        name = f"{prefix}_{uuid.uuid4().hex[:16]}"
        with psycopg.connect(self.admin_url, autocommit=True, connect_timeout=10) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        self._created.append(name)
        return with_database(self.admin_url, name)

    def stop(self) -> None:
        """Stop a server this process started and delete it, or drop the databases made here."""
        if self.data_dir is None:
            self._drop_created()
            return
        if self.bin_dir is not None:
            with contextlib.suppress(subprocess.SubprocessError, OSError):
                _run(
                    [self.bin_dir / "pg_ctl", "stop", "-D", self.data_dir, "-m", "immediate", "-w"]
                )
        shutil.rmtree(self.data_dir.parent, ignore_errors=True)
        self.data_dir = None

    def _drop_created(self) -> None:
        with (
            contextlib.suppress(psycopg.Error),
            psycopg.connect(self.admin_url, autocommit=True, connect_timeout=10) as conn,
        ):
            for name in self._created:
                conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        self._created.clear()


def find_bin_dir() -> Path | None:
    """The directory holding ``initdb`` and ``pg_ctl``, the newest version first."""

    def version(path: str) -> tuple[int, ...]:
        name = Path(path).parent.parent.name
        return tuple(int(p) for p in name.split(".") if p.isdigit()) or (0,)

    for initdb in sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=version, reverse=True):
        if (Path(initdb).parent / "pg_ctl").exists():
            return Path(initdb).parent
    on_path = shutil.which("initdb")
    if on_path and shutil.which("pg_ctl"):
        return Path(on_path).parent
    return None


def _as_postgres() -> dict[str, Any]:
    """subprocess arguments that run a binary as the postgres user when we are root."""
    if os.geteuid() != 0:
        return {}
    try:
        user = pwd.getpwnam(SYSTEM_USER)
    except KeyError as err:
        raise PostgresUnavailableError(
            f"running as root, and there is no '{SYSTEM_USER}' user to run PostgreSQL as "
            f"(PostgreSQL refuses root): {HINT}"
        ) from err
    return {"user": user.pw_uid, "group": user.pw_gid, "extra_groups": []}


def _run(cmd: list[Any], **kwargs: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(c) for c in cmd],
        capture_output=True,
        text=True,
        timeout=START_TIMEOUT_S,
        check=True,
        **_as_postgres(),
        **kwargs,
    )


def _failure(what: str, err: BaseException, log: Path | None = None) -> PostgresUnavailableError:
    detail = str(err)
    if isinstance(err, subprocess.CalledProcessError):
        detail = (err.stderr or err.stdout or "").strip()[-2000:] or detail
    if log is not None and log.exists():
        detail += "\n--- server log ---\n" + log.read_text(errors="replace")[-2000:]
    return PostgresUnavailableError(f"could not {what}: {detail}\n({HINT})")


def start_local(bin_dir: Path, attempts: int = 3) -> PostgresServer:
    """initdb and start a private cluster under a new temporary directory."""
    base = Path(tempfile.mkdtemp(prefix="visc-pg-"))  # short: the unix socket lives here
    ids = _as_postgres()
    if ids:
        os.chown(base, ids["user"], ids["group"])
    data, log = base / "data", base / "server.log"
    try:
        _run([bin_dir / "initdb", "-D", data, "-U", SUPERUSER, "--auth=trust",
              "-E", "UTF8", "--locale=C", "--no-sync"], cwd=base)  # fmt: skip
    except (subprocess.SubprocessError, OSError) as err:
        shutil.rmtree(base, ignore_errors=True)
        raise _failure(f"initdb a PostgreSQL cluster with {bin_dir}", err) from err
    for attempt in range(attempts):
        port = free_port()
        options = f"-p {port} -k {base} {SERVER_OPTIONS}"
        try:
            _run([bin_dir / "pg_ctl", "start", "-D", data, "-l", log, "-w",
                  "-t", START_TIMEOUT_S, "-o", options], cwd=base)  # fmt: skip
        except (subprocess.SubprocessError, OSError) as err:
            if attempt + 1 < attempts and "could not bind" in _read(log):
                continue  # another process took the port in between: try another
            shutil.rmtree(base, ignore_errors=True)
            raise _failure(f"start PostgreSQL with {bin_dir}", err, log) from err
        url = f"postgresql://{SUPERUSER}@127.0.0.1:{port}/postgres"
        return PostgresServer(admin_url=url, data_dir=data, bin_dir=bin_dir)
    raise AssertionError("unreachable")  # pragma: no cover


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def start_postgres() -> PostgresServer:
    """The server named by ``VISC_TEST_POSTGRES_URL``, or a fresh local one.

    Raises:
        PostgresUnavailableError: neither is possible; the message says why and what to do.
    """
    external = environment_flag("TEST_POSTGRES_URL")
    if external:
        try:
            with psycopg.connect(external, autocommit=True, connect_timeout=10):
                pass
        except psycopg.Error as err:
            raise PostgresUnavailableError(
                f"VISC_TEST_POSTGRES_URL is set but the server cannot be reached: {err}"
            ) from err
        return PostgresServer(admin_url=external)
    bin_dir = find_bin_dir()
    if bin_dir is None:
        raise PostgresUnavailableError(f"no PostgreSQL binaries (initdb, pg_ctl) found: {HINT}")
    return start_local(bin_dir)


@contextlib.contextmanager
def running_postgres() -> Iterator[PostgresServer]:
    """A server for the duration of the block, stopped and removed afterwards."""
    server = start_postgres()
    try:
        yield server
    finally:
        server.stop()
