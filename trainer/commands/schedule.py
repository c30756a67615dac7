"""``--every S`` of the scheduled trainer commands (``visc train fleet``, ``visc train round``)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from shared.errors import VISCError
from shared.observability import event


def run_on_schedule(
    once: Callable[[str | None], int],
    round_id: str | None,
    every_s: float | None,
    stop: threading.Event,
    logger: logging.Logger,
    kind: str,
) -> int:
    """``once(round_id)`` and its exit code when ``every_s`` is None; else ``once(None)`` every
    ``every_s`` seconds (from one start to the next) until ``stop`` is set, then 0.

    A scheduled round that fails is logged as ``{kind}_round_error`` (or
    ``{kind}_round_internal_error`` with its traceback) and does not end the schedule.
    """
    if every_s is None:
        return once(round_id)
    code = 0
    while True:
        started = time.monotonic()
        try:
            code = once(None)
        except VISCError as err:
            event(logger, f"{kind}_round_error", logging.ERROR, error=str(err))
            code = err.exit_code
        except Exception:
            logger.exception(f"{kind}_round_internal_error")
            code = 1
        if stop.wait(max(every_s - (time.monotonic() - started), 0.0)):
            break
    event(logger, f"{kind}_rounds_stopped", last_exit_code=code)
    return 0
