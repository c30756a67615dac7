"""Waiting in tests for something another thread or process makes true: the one ``wait_until``."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(
    condition: Callable[[], object],
    *,
    timeout_s: float = 30.0,
    interval_s: float = 0.02,
    message: str = "the condition",
) -> None:
    """Poll ``condition`` every ``interval_s`` until it is true, or fail after ``timeout_s``.

    The condition is checked once more at the deadline, so a slow machine that wakes late
    still sees a condition that came true meanwhile. An exception the condition raises
    propagates at once (a check can fail fast, e.g. when the process it watches exited).

    Args:
        condition: the check; any truthy value ends the wait.
        timeout_s: how long to wait at most (seconds).
        interval_s: the pause between checks (seconds).
        message: what is waited for, e.g. ``"every log uploaded"``; it names the timeout.

    Raises:
        AssertionError: ``condition`` was still false after ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {message}")
        time.sleep(interval_s)
