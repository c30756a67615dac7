"""The processes of a ``visc demo`` run: ``visc`` commands run, started, awaited and stopped,
each with its log under ``WORK/logs/``."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from shared.errors import GateError, UnavailableError

VISC = [sys.executable, "-m", "visc"]
STOP_GRACE_S = 15.0
MODEL_NAME = "radar-flow"
#: The ingest's reply-signing key under the demo's folder (``visc ingest keygen``); every vehicle
#: trusts its ``.pub`` (``--ingest-key``).
INGEST_KEY = Path("keys") / "ingest.key"


class Demo:
    """The processes of one demo run, their log files and the shared data directory."""

    def __init__(self, work: Path, available: set[str]) -> None:
        self.work = work
        self.available = available
        self.missing: list[str] = []
        self.background: list[tuple[str, subprocess.Popen[bytes]]] = []
        (work / "logs").mkdir(parents=True, exist_ok=True)

    def base(self) -> list[str]:
        return [*VISC, "--data-dir", str(self.work)]

    def has(self, command: str, stage: str) -> bool:
        if command in self.available:
            return True
        print(f"demo: {stage}: not built yet (`visc {command}` is missing)", flush=True)
        self.missing.append(stage)
        return False

    def run(self, stage: str, args: Sequence[str], env: dict[str, str] | None = None) -> str:
        """Run one ``visc`` command to completion; its output goes to logs/STAGE.log."""
        log = self.work / "logs" / f"{stage}.log"
        started = time.monotonic()
        with log.open("ab") as out:
            result = subprocess.run(
                [*self.base(), *args], stdout=subprocess.PIPE, stderr=out, env=env, check=False
            )
            out.write(result.stdout)
        if result.returncode != 0:
            raise GateError(f"{stage} failed (exit {result.returncode}); see {log}\n{tail(log)}")
        print(f"demo: {stage}: done in {time.monotonic() - started:.1f} s", flush=True)
        return result.stdout.decode()

    def start(
        self,
        name: str,
        args: Sequence[str],
        env: dict[str, str] | None = None,
        stdout: Path | None = None,
    ) -> None:
        """Start a long-running ``visc`` process; it is stopped when the demo ends.

        Its stderr goes to logs/NAME.log, and so does its stdout unless ``stdout`` names a file.
        """
        log = (self.work / "logs" / f"{name}.log").open("ab")
        out = log if stdout is None else stdout.open("wb")
        proc = subprocess.Popen([*self.base(), *args], stdout=out, stderr=log, env=env)
        self.background.append((name, proc))

    def wait_exit(self, name: str, timeout_s: float) -> int:
        """Wait until background process ``name`` exits (the others must stay up); its code."""
        proc = next(p for n, p in self.background if n == name)
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None:
            self.check_alive(skip=name)
            if time.monotonic() > deadline:
                log = self.work / "logs" / f"{name}.log"
                raise UnavailableError(
                    f"demo: gave up waiting for {name} to finish after {timeout_s:.0f} s; "
                    f"see {log}\n{tail(log)}"
                )
            time.sleep(0.5)
        self.background = [(n, p) for n, p in self.background if p is not proc]
        return proc.returncode

    def wait_for_event(self, name: str, event_name: str, timeout_s: float = 120.0) -> None:
        """Wait until background process ``name`` has logged the event ``event_name``."""
        log = self.work / "logs" / f"{name}.log"

        def logged() -> bool:
            return log.exists() and f" {event_name}" in log.read_text(errors="replace")

        wait_for(f"{name} to log {event_name}", logged, timeout_s, self)

    def check_alive(self, skip: str | None = None) -> None:
        for name, proc in self.background:
            if name != skip and proc.poll() is not None:
                log = self.work / "logs" / f"{name}.log"
                raise GateError(f"{name} exited with {proc.returncode}; see {log}\n{tail(log)}")

    def stop(self, names: set[str] | None = None) -> None:
        """SIGTERM the named (default: all) background processes, then wait or kill."""
        chosen = [(n, p) for n, p in self.background if names is None or n in names]
        for _, proc in chosen:
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + STOP_GRACE_S
        for _, proc in chosen:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.background = [(n, p) for n, p in self.background if (n, p) not in chosen]


def tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of a log file ("" when it cannot be read)."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def wait_for(what: str, done: Callable[[], bool], timeout_s: float, demo: Demo) -> None:
    """Poll ``done`` every second until it holds; fail when a process died or time ran out."""
    deadline = time.monotonic() + timeout_s
    while not done():
        demo.check_alive()
        if time.monotonic() > deadline:
            raise UnavailableError(f"demo: gave up waiting for {what} after {timeout_s:.0f} s")
        time.sleep(1.0)


@contextmanager
def stopping_all(demo: Demo) -> Iterator[Demo]:
    """``demo``, with every background process it started stopped on the way out."""
    try:
        yield demo
    finally:
        demo.stop()
