"""tests.waiting.wait_until: returns once the condition holds, names what it waited for."""

from __future__ import annotations

import pytest

from tests.waiting import wait_until


def test_it_returns_as_soon_as_the_condition_holds() -> None:
    calls: list[int] = []

    def third_time() -> bool:
        calls.append(1)
        return len(calls) >= 3

    wait_until(third_time, timeout_s=10.0, interval_s=0.001)
    assert len(calls) == 3


def test_a_condition_never_met_fails_naming_what_was_awaited_and_the_timeout() -> None:
    with pytest.raises(AssertionError, match=r"timed out after 0.05 s waiting for the log"):
        wait_until(lambda: False, timeout_s=0.05, interval_s=0.01, message="the log")


def test_an_error_in_the_condition_ends_the_wait_at_once() -> None:
    def exited() -> bool:
        raise AssertionError("the process exited")

    with pytest.raises(AssertionError, match="the process exited"):
        wait_until(exited, timeout_s=60.0)
