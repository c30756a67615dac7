"""How a ``visc`` process stops: SIGINT and SIGTERM, handled one way by every daemon.

Two styles, one mechanism. ``with stop_signals():`` makes a stop signal raise
:class:`StopRequested` in the main thread (for a main thread that only waits: raising keeps the
handler free of locks the interrupted thread may hold, and the exception unwinds the ``with``
blocks that close sessions and files). ``with stop_signals(stop_event):`` sets the event instead,
for a main thread that polls it. Either way, the first signal's name is kept (and, by default,
further signals are ignored); the previous handlers come back on exit.

A stop that is still not done ``stacks_after_s`` after its signal writes the stack of every
thread to stderr, once (:mod:`faulthandler`, from its own thread: it works while a thread holds
the GIL or waits in native code), so a shutdown that hangs says where.
"""

from __future__ import annotations

import faulthandler
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Seconds after the stop signal before a shutdown still under way writes every thread's stack.
STACKS_AFTER_S = 25.0  # before the SIGKILL of deploy/'s supervisors (30 s or more)


class StopRequested(BaseException):
    """Raised in the main thread when a stop signal arrives.

    A BaseException, like KeyboardInterrupt, so that no ``except Exception`` on the way up (a
    logging handler's ``emit``, a daemon's step guard) can swallow it and leave the process
    running with its stop signals already ignored.
    """

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


class StopState:
    """What :func:`stop_signals` saw: the first stop signal's name, or None."""

    def __init__(self) -> None:
        self.signal_name: str | None = None


@contextmanager
def stop_signals(
    event: threading.Event | None = None,
    *,
    ignore_repeats: bool = True,
    stacks_after_s: float | None = STACKS_AFTER_S,
) -> Iterator[StopState]:
    """Turn SIGINT/SIGTERM into :class:`StopRequested` (or ``event.set()``) while inside.

    With ``ignore_repeats`` (the default) signals after the first are ignored, so a shutdown
    that takes a while is not cut short by an impatient second signal. ``stacks_after_s``
    (None: never) after the first signal, a shutdown still inside writes every thread's stack
    to stderr; leaving the ``with`` cancels that.
    """
    state = StopState()

    def handle(signum: int, _frame: FrameType | None) -> None:
        if ignore_repeats:
            for sig in STOP_SIGNALS:
                signal.signal(sig, signal.SIG_IGN)
        first = state.signal_name is None
        state.signal_name = signal.Signals(signum).name
        if first and stacks_after_s is not None:
            faulthandler.dump_traceback_later(stacks_after_s, exit=False)
        if event is None:
            raise StopRequested(state.signal_name)
        event.set()

    previous = {sig: signal.signal(sig, handle) for sig in STOP_SIGNALS}
    try:
        yield state
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if stacks_after_s is not None and state.signal_name is not None:  # it was armed
            faulthandler.cancel_dump_traceback_later()


def wait_in_main_thread(event: threading.Event, poll_s: float = 0.2) -> None:
    """Wait until ``event`` is set, waking every ``poll_s`` so signal handlers can run.

    A stop signal may be delivered to any thread (Zenoh's runtime has many); Python then runs
    its handler only when the main thread next executes bytecode, which an untimed
    ``event.wait()`` never does. Polling bounds that delay.
    """
    while not event.wait(poll_s):
        pass
