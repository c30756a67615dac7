"""Real Zenoh routers on loopback for the transport tests: in-process or as ``visc router``.

Ports are picked free for each router (the suite runs under xdist), never fixed.
"""

from __future__ import annotations

import os
import resource
import selectors
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared.config import ZenohSettings
from shared.transport.router import open_router
from shared.transport.session import open_session

START_TIMEOUT_S = 20.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def client_settings(endpoint: str, **kwargs: object) -> ZenohSettings:
    return ZenohSettings(mode="client", connect=[endpoint], **kwargs)


class RouterProcess:
    """``visc router`` in a subprocess; ``start()`` returns once it logged ``router_started``."""

    def __init__(
        self,
        endpoint: str,
        tmp_path: Path,
        *extra: str,
        open_files: int | None = None,
        hard_open_files: int | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.open_files = open_files  # the soft descriptor limit it starts with, if given
        self.hard_open_files = hard_open_files  # and the hard one
        self.args = [sys.executable, "-m", "visc", "router", "--listen", endpoint, *extra]
        self.env = {**os.environ, "VISC_DATA_DIR": str(tmp_path / "data"), "VISC_LOG_LEVEL": "info"}
        self.env.pop("VISC_CONFIG", None)
        self.proc: subprocess.Popen[bytes] | None = None
        self.lines: list[str] = []
        self._partial = b""  # output read past the last complete line
        self._read = 0  # lines of self.lines that wait_for has looked at

    def start(self) -> str:
        """Start it and return its ``router_started`` line."""
        self.lines, self._partial, self._read = [], b"", 0
        # Unbuffered bytes: the selector below sees the pipe, so nothing may sit in a reader's
        # buffer (two log lines in one read made a buffered readline() wait for a third).
        self.proc = subprocess.Popen(
            self.args,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            bufsize=0,
            env=self.env,
            preexec_fn=self._limit_open_files if self.open_files is not None else None,
        )
        return self.wait_for("router_started")

    def _limit_open_files(self) -> None:
        assert self.open_files is not None
        hard = self.hard_open_files or resource.getrlimit(resource.RLIMIT_NOFILE)[1]
        resource.setrlimit(resource.RLIMIT_NOFILE, (self.open_files, hard))

    def wait_for(self, text: str, timeout_s: float = START_TIMEOUT_S) -> str:
        """The first line not looked at before that holds ``text``, waiting for it."""
        assert self.proc is not None
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        with selectors.DefaultSelector() as selector:
            selector.register(self.proc.stdout, selectors.EVENT_READ)
            while True:
                while self._read < len(self.lines):
                    line = self.lines[self._read]
                    self._read += 1
                    if text in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or not selector.select(left) or not self._read_more():
                    break
        raise AssertionError(f"no {text!r} from {self.args}; output so far: {self.lines}")

    def _read_more(self) -> bool:
        """Read what the pipe holds into complete lines; False at the end of the output."""
        assert self.proc is not None
        assert self.proc.stdout is not None
        data = os.read(self.proc.stdout.fileno(), 65536)
        if not data:
            return False
        *complete, self._partial = (self._partial + data).split(b"\n")
        self.lines.extend(line.decode(errors="replace") + "\n" for line in complete)
        return True

    def signal(self, signum: int) -> int:
        """Send ``signum`` and return the exit code."""
        assert self.proc is not None
        self.proc.send_signal(signum)
        return self.proc.wait(timeout=START_TIMEOUT_S)

    def output(self) -> str:
        assert self.proc is not None
        assert self.proc.stdout is not None
        rest = b""
        if self.proc.poll() is not None:
            rest = self._partial + self.proc.stdout.read()
        return "".join(self.lines) + rest.decode(errors="replace")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=START_TIMEOUT_S)


@pytest.fixture
def router_process(tmp_path: Path) -> Iterator[RouterProcess]:
    router = RouterProcess(free_endpoint(), tmp_path)
    try:
        yield router
    finally:
        router.stop()


@pytest.fixture(scope="module")
def router_endpoint() -> Iterator[str]:
    """An in-process router for the module's tests."""
    endpoint = free_endpoint()
    with open_router(ZenohSettings(listen=[endpoint])):
        yield endpoint


@pytest.fixture(scope="module")
def server(router_endpoint: str) -> Iterator[zenoh.Session]:
    with open_session(client_settings(router_endpoint)) as session:
        yield session


@pytest.fixture(scope="module")
def client(router_endpoint: str) -> Iterator[zenoh.Session]:
    with open_session(client_settings(router_endpoint)) as session:
        yield session
