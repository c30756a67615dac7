"""Stop signals: raised as StopRequested, or setting an event; handlers restored afterwards; a
stop that takes too long writes the threads' stacks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import pytest

from shared.signals import StopRequested, stop_signals


def test_sigterm_raises_stop_requested_in_the_main_thread() -> None:
    before = signal.getsignal(signal.SIGTERM)

    def signalled_wait() -> None:
        with stop_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            threading.Event().wait(5)  # the handler raises out of this wait

    with pytest.raises(StopRequested) as caught:
        signalled_wait()
    assert caught.value.signal_name == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before


def test_with_an_event_a_signal_sets_it_and_later_signals_are_ignored() -> None:
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when run in a shell's background job
    stop = threading.Event()
    with stop_signals(stop) as state:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.wait(5)
        os.kill(os.getpid(), signal.SIGTERM)  # ignored: shutdown is under way
    assert state.signal_name == "SIGINT"
    assert signal.getsignal(signal.SIGINT) is before


_SLOW_STOP = """
import os, signal, sys, threading, time
from shared.signals import stop_signals
stop = threading.Event()
def stuck_in_shutdown(seconds):
    time.sleep(seconds)
with stop_signals(stop, stacks_after_s=0.3):
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop.wait(5)
    stuck_in_shutdown(float(sys.argv[1]))
time.sleep(float(sys.argv[2]))
print("stopped")
"""


def _slow_stop(inside_s: float, after_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _SLOW_STOP, str(inside_s), str(after_s)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )


def test_a_stop_still_under_way_after_stacks_after_s_writes_every_threads_stack() -> None:
    done = _slow_stop(inside_s=2.0, after_s=0.0)
    assert done.stdout.strip() == "stopped"  # the dump does not end the process
    assert "most recent call first" in done.stderr
    assert "stuck_in_shutdown" in done.stderr


def test_leaving_the_with_in_time_writes_no_stacks() -> None:
    done = _slow_stop(inside_s=0.0, after_s=1.0)
    assert done.stdout.strip() == "stopped"
    assert done.stderr == ""
