"""Real ``visc`` commands as subprocesses for end-to-end tests, their output in log files.

Each process writes to a file (never a pipe that could fill); tests wait on the files' contents
and on the state the processes leave, never on fixed sleeps.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from tests.waiting import wait_until

START_TIMEOUT_S = 120.0  # a loaded 2-core machine starts a visc command slowly


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def env_for(data_dir: Path, **settings: object) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("VISC_")}
    env["VISC_DATA_DIR"] = str(data_dir)
    # A native abort (SIGABRT at exit) then leaves every thread's Python stack in the output.
    env["PYTHONFAULTHANDLER"] = "1"
    env.update({f"VISC_{k.upper()}": str(v) for k, v in settings.items()})
    return env


def visc(data_dir: Path, *args: str, **settings: object) -> subprocess.CompletedProcess[str]:
    """Run one ``visc`` command to completion."""
    return subprocess.run(
        [sys.executable, "-m", "visc", *args],
        env=env_for(data_dir, **settings),
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )


class Process:
    """One long-running ``visc`` command, restartable, its output in ``<name>-<n>.log``."""

    def __init__(self, name: str, data_dir: Path, args: list[str], **settings: object) -> None:
        self.name = name
        self.data_dir = data_dir
        self.args = [sys.executable, "-m", "visc", *args]
        self.settings = settings
        self.proc: subprocess.Popen[bytes] | None = None
        self.starts = 0

    @property
    def log_path(self) -> Path:
        return self.data_dir / f"{self.name}-{self.starts}.log"

    def start(self, ready: str | None = None, *extra: str) -> Process:
        self.starts += 1
        self.data_dir.mkdir(parents=True, exist_ok=True)
        with self.log_path.open("wb") as out:
            self.proc = subprocess.Popen(
                [*self.args, *extra],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=env_for(self.data_dir, **self.settings),
            )
        if ready is not None:
            self.wait_for(ready)
        return self

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def wait_for(self, text: str, timeout_s: float = START_TIMEOUT_S) -> None:
        def seen() -> bool:
            if text in self.output():
                return True
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(f"{self.name} exited: {self.output()}")
            return False

        wait_until(seen, timeout_s=timeout_s, message=f"{text!r} from {self.name}")

    def kill(self) -> None:
        """SIGKILL: no cleanup of any kind runs."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=START_TIMEOUT_S)

    def terminate(self) -> int:
        """SIGTERM and wait for the exit code; a process that does not stop in time is aborted
        (SIGABRT: faulthandler writes every thread's stack to its log) and the test fails with
        the end of that log."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=START_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGABRT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()
            raise AssertionError(
                f"{self.name} did not stop within {START_TIMEOUT_S:g}s of SIGTERM; the end of "
                f"its log (with the stacks of its threads at SIGABRT):\n{self.output()[-20000:]}"
            ) from None
