"""The project's one retry policy: exponential backoff with jitter, a capped delay, a deadline.

:class:`RetryPolicy` is a frozen value built from :class:`shared.config.RetrySettings`. Its
:meth:`RetryPolicy.call` retries a function on the exception types it is told are transient;
:class:`Backoff` is the same schedule for a daemon loop that backs off after a failed step and
starts over after a good one. The clock, the sleep and the random source are arguments, so tests
replace them and never sleep.

When ``call`` gives up it re-raises the last error itself, not a wrapper: callers catch the
same types whether or not a retry happened, the exception's own cause chain is untouched, and a
note (:pep:`678`) records how many attempts were made over how long.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TypeVar

from shared.config import RetrySettings
from shared.errors import ConfigError, UnavailableError

T = TypeVar("T")

Clock = Callable[[], float]
Sleep = Callable[[float], None]
OnRetry = Callable[[int, BaseException, float], None]


@dataclass(frozen=True)
class RetryPolicy:
    """When and how long to wait before trying again.

    Attempt ``n`` (counting from 1) that fails is followed by a delay of
    ``min(max_delay_s, initial_s * multiplier ** (n - 1))``, of which the share ``jitter`` is
    drawn at random: the delay actually slept lies in ``[d * (1 - jitter), d]``, so it never
    exceeds the cap and many clients that failed together spread out.

    Attributes:
        initial_s: the first delay.
        multiplier: growth factor of the delay per attempt (1 = constant delay).
        max_delay_s: cap on a single delay.
        jitter: share of each delay drawn at random, in [0, 1].
        max_time_s: give up when the next delay would end past this many seconds after the first
            attempt started.
        max_attempts: give up after this many attempts; None = limited by ``max_time_s`` only.
    """

    initial_s: float = 0.2
    multiplier: float = 2.0
    max_delay_s: float = 10.0
    jitter: float = 0.5
    max_time_s: float = 60.0
    max_attempts: int | None = None

    def __post_init__(self) -> None:
        problems = []
        if not self.initial_s > 0:
            problems.append(f"initial_s={self.initial_s} must be > 0")
        if not self.multiplier >= 1:
            problems.append(f"multiplier={self.multiplier} must be >= 1")
        if not self.max_delay_s > 0:
            problems.append(f"max_delay_s={self.max_delay_s} must be > 0")
        if not 0 <= self.jitter <= 1:
            problems.append(f"jitter={self.jitter} must be in [0, 1]")
        if not self.max_time_s > 0:
            problems.append(f"max_time_s={self.max_time_s} must be > 0")
        if self.max_attempts is not None and self.max_attempts < 1:
            problems.append(f"max_attempts={self.max_attempts} must be >= 1 or None")
        if problems:
            raise ConfigError("invalid retry policy: " + "; ".join(problems))

    @classmethod
    def from_settings(cls, settings: RetrySettings) -> RetryPolicy:
        """The policy the ``retry`` settings section describes."""
        return cls(
            initial_s=settings.initial_s,
            multiplier=settings.multiplier,
            max_delay_s=settings.max_delay_s,
            jitter=settings.jitter,
            max_time_s=settings.max_time_s,
            max_attempts=settings.max_attempts,
        )

    def base_delay(self, failures: int) -> float:
        """The delay before jitter after ``failures`` consecutive failures (1 or more)."""
        steps = max(failures - 1, 0)
        if self.multiplier > 1:
            # Past the cap, return it without computing multiplier ** steps (which overflows).
            if steps >= math.log(self.max_delay_s / self.initial_s, self.multiplier):
                return self.max_delay_s
            return min(self.initial_s * self.multiplier**steps, self.max_delay_s)
        return min(self.initial_s, self.max_delay_s)

    def jittered(self, delay: float, rng: random.Random) -> float:
        """``delay`` with its random share drawn from ``rng``."""
        return delay * (1.0 - self.jitter * rng.random())

    def delays(self, rng: random.Random | None = None) -> Iterator[float]:
        """The sleeps between attempts, in order: ``max_attempts - 1`` of them, or endless."""
        rng = rng or random.Random()
        failures = 0
        while self.max_attempts is None or failures < self.max_attempts - 1:
            failures += 1
            yield self.jittered(self.base_delay(failures), rng)

    def call(
        self,
        fn: Callable[[], T],
        *,
        retry_on: tuple[type[BaseException], ...] = (UnavailableError,),
        retry_if: Callable[[BaseException], bool] | None = None,
        clock: Clock = time.monotonic,
        sleep: Sleep = time.sleep,
        rng: random.Random | None = None,
        on_retry: OnRetry | None = None,
    ) -> T:
        """Return ``fn()``, retrying it while it raises one of ``retry_on``.

        Any other exception propagates at once. The policy never sleeps past its deadline: when
        attempts run out, or the next delay would end more than ``max_time_s`` after the start,
        the last error is re-raised as it is, with a note saying how long was tried.

        Args:
            fn: the operation; it must be safe to repeat.
            retry_on: exception types that mean "try again later".
            retry_if: when given, an error of ``retry_on`` is retried only if this says so
                (e.g. one SQLite error message among the type's many); else it propagates.
            clock: monotonic seconds.
            sleep: waits the given seconds.
            rng: source of jitter (default: a fresh ``random.Random``).
            on_retry: told ``(attempt, error, delay)`` before each sleep, e.g. to log it.
        """
        start = clock()
        delays = self.delays(rng)
        attempt = 0
        while True:
            attempt += 1
            try:
                return fn()
            except retry_on as err:
                if retry_if is not None and not retry_if(err):
                    raise
                delay = next(delays, None)
                elapsed = clock() - start
                if delay is None or elapsed + delay > self.max_time_s:
                    err.add_note(
                        f"gave up after {attempt} attempt(s) in {elapsed:.3g}s "
                        f"(max_attempts={self.max_attempts}, max_time_s={self.max_time_s})"
                    )
                    raise
                if on_retry is not None:
                    on_retry(attempt, err, delay)
                sleep(delay)


class Backoff:
    """The policy's delays for a daemon loop: ``next_delay()`` after a failure, ``reset()`` after
    a success. It never gives up (a daemon keeps trying); the delay stays at the cap.
    """

    def __init__(self, policy: RetryPolicy, rng: random.Random | None = None) -> None:
        self.policy = policy
        self.failures = 0
        self._rng = rng or random.Random()

    def next_delay(self) -> float:
        """Count one more failure and return how long to wait before the next try."""
        self.failures += 1
        return self.policy.jittered(self.policy.base_delay(self.failures), self._rng)

    def reset(self) -> None:
        """Forget past failures: the next delay is the initial one again."""
        self.failures = 0
