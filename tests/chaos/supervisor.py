"""The chaos run's supervisor: real ``visc`` processes, random ``kill -9``, restarts.

Each part of the loop is a :class:`~tests.servers.visc.Process` with a role (``edge``,
``ingest``, ``router``, ``worker``). :class:`Supervisor` does what systemd's ``Restart=always``
does for each of them (a process that died is started again after a short delay) and, while
kills are left, sends ``SIGKILL`` to a random running process at random moments. Everything is
drawn from one seeded :class:`random.Random`, so a run's schedule of victims and delays is
reproducible (what the processes do meanwhile is not).
"""

from __future__ import annotations

import random
import signal
import subprocess
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from tests.servers.visc import Process

ROLES = ("edge", "ingest", "router", "worker")


@dataclass
class Part:
    """One supervised process: its role, how to (re)start it, and when it is due back."""

    role: str
    process: Process
    ready: str  # what its output says once it serves (the first start is waited for)
    extra_args: Callable[[int], list[str]] = field(default=lambda _start: [])
    restart_at: float | None = None  # monotonic time of the pending restart, None when up
    started_ns: int = 0  # wall clock of the latest start

    def start(self) -> None:
        self.started_ns = time.time_ns()
        self.process.start(None, *self.extra_args(self.process.starts + 1))
        self.restart_at = None

    def is_ready(self) -> bool:
        return self.ready in self.process.output()

    def running(self) -> bool:
        proc = self.process.proc
        return self.restart_at is None and proc is not None and proc.poll() is None


@dataclass(frozen=True)
class Pacing:
    """How often the supervisor kills and how soon it restarts (seconds, uniform ranges)."""

    kill_gap_s: tuple[float, float] = (2.0, 6.0)
    restart_delay_s: tuple[float, float] = (0.5, 3.0)


class Supervisor:
    """Restarts dead parts after a delay and sends ``kills`` random ``kill -9`` to live ones."""

    def __init__(self, parts: list[Part], kills: int, rng: random.Random, pacing: Pacing) -> None:
        self.parts = parts
        self.kills_left = kills
        self.rng = rng
        self.pacing = pacing
        self.kills: Counter[str] = Counter()
        self.restarts: Counter[str] = Counter()
        self.exits: Counter[str] = Counter()  # deaths the supervisor did not cause
        self.kills_starting: Counter[str] = Counter()  # victims not serving yet (still starting)
        self._next_kill = time.monotonic() + rng.uniform(*pacing.kill_gap_s)

    def arm(self) -> None:
        """Draw the first kill's moment from now (call when the loop is up)."""
        self._next_kill = time.monotonic() + self.rng.uniform(*self.pacing.kill_gap_s)

    def start_all(self) -> None:
        for part in self.parts:
            part.start()

    def tick(self, *, killing: bool = True) -> None:
        """One round: restart what is due, notice unexpected exits, kill when it is time."""
        now = time.monotonic()
        for part in self.parts:
            if part.restart_at is not None and now >= part.restart_at:
                part.start()
                self.restarts[part.role] += 1
            elif part.restart_at is None and not part.running():
                self.exits[part.role] += 1
                self._schedule_restart(part, now)
        if killing and self.kills_left > 0 and now >= self._next_kill:
            self._kill_one(now)

    def _kill_one(self, now: float) -> None:
        live = [p for p in self.parts if p.running()]
        roles = sorted({p.role for p in live})
        if not roles:
            return
        role = self.rng.choice(roles)
        victim = self.rng.choice([p for p in live if p.role == role])
        starting = not victim.is_ready()
        victim.process.kill()
        self.kills[role] += 1
        self.kills_starting[role] += starting
        self.kills_left -= 1
        self._schedule_restart(victim, now)
        self._next_kill = now + self.rng.uniform(*self.pacing.kill_gap_s)

    def _schedule_restart(self, part: Part, now: float) -> None:
        part.restart_at = now + self.rng.uniform(*self.pacing.restart_delay_s)

    def all_up(self) -> bool:
        return all(p.running() for p in self.parts)

    def stop_all(self, timeout_s: float = 60.0) -> None:
        """SIGTERM every part at once, then SIGKILL whatever has not stopped in ``timeout_s``."""
        procs = [p.process.proc for p in self.parts if p.process.proc is not None]
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for proc in procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
