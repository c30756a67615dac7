"""Stop signals: raised as StopRequested, or setting an event; handlers restored afterwards."""

from __future__ import annotations

import os
import signal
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
