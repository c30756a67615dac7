"""The retry policy, with a fake clock, sleep and random source: nothing here really sleeps."""

from __future__ import annotations

import itertools
import random

import pytest

from shared.config import RetrySettings
from shared.errors import ConfigError, InvalidInputError, UnavailableError
from shared.retry import Backoff, RetryPolicy


class FakeTime:
    """A clock that only moves when ``sleep`` is called (or a test advances it)."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


class Flaky:
    """Raises ``error`` for the first ``failures`` calls, then returns ``"ok"``."""

    def __init__(self, failures: int, error: Exception | None = None) -> None:
        self.failures = failures
        self.error = error or UnavailableError("backend down")
        self.calls = 0

    def __call__(self) -> str:
        self.calls += 1
        if self.calls <= self.failures:
            raise self.error
        return "ok"


def no_jitter(**kwargs: float | int | None) -> RetryPolicy:
    return RetryPolicy(**{"jitter": 0.0, **kwargs})  # type: ignore[arg-type]


def test_delays_grow_exponentially_until_the_cap() -> None:
    policy = no_jitter(initial_s=0.5, multiplier=2.0, max_delay_s=5.0)
    assert list(itertools.islice(policy.delays(), 7)) == [0.5, 1.0, 2.0, 4.0, 5.0, 5.0, 5.0]


def test_constant_delay_when_multiplier_is_one() -> None:
    policy = no_jitter(initial_s=0.3, multiplier=1.0, max_delay_s=5.0)
    assert list(itertools.islice(policy.delays(), 4)) == [0.3] * 4


def test_base_delay_stays_at_the_cap_after_very_many_failures() -> None:
    policy = no_jitter(initial_s=0.1, multiplier=3.0, max_delay_s=7.0)
    assert policy.base_delay(10**9) == 7.0


def test_jittered_delays_stay_within_their_share_of_the_base_delay() -> None:
    policy = RetryPolicy(initial_s=1.0, multiplier=2.0, max_delay_s=8.0, jitter=0.25)
    rng = random.Random(7)
    delays = list(itertools.islice(policy.delays(rng), 200))
    for n, delay in enumerate(delays, start=1):
        base = policy.base_delay(n)
        assert base * 0.75 <= delay <= base
    assert len(set(delays)) > 100  # really random, not the same value each time


def test_full_jitter_never_exceeds_the_cap() -> None:
    policy = RetryPolicy(initial_s=1.0, multiplier=2.0, max_delay_s=3.0, jitter=1.0)
    assert all(0.0 <= d <= 3.0 for d in itertools.islice(policy.delays(random.Random(1)), 100))


def test_delays_are_finite_when_max_attempts_is_set() -> None:
    assert len(list(no_jitter(max_attempts=4).delays())) == 3
    assert list(no_jitter(max_attempts=1).delays()) == []


def test_call_returns_after_transient_failures_sleeping_the_schedule() -> None:
    fake = FakeTime()
    flaky = Flaky(failures=3)
    policy = no_jitter(initial_s=0.1, multiplier=3.0, max_delay_s=10.0)
    assert policy.call(flaky, clock=fake.clock, sleep=fake.sleep) == "ok"
    assert flaky.calls == 4
    assert fake.sleeps == pytest.approx([0.1, 0.3, 0.9])


def test_call_gives_up_after_max_attempts_and_reraises_the_last_error() -> None:
    fake = FakeTime()
    errors = iter([UnavailableError(f"down {i}") for i in range(10)])

    def failing() -> None:
        raise next(errors)

    with pytest.raises(UnavailableError, match="down 2") as info:
        no_jitter(max_attempts=3).call(failing, clock=fake.clock, sleep=fake.sleep)
    assert len(fake.sleeps) == 2
    assert any("gave up after 3 attempt(s)" in note for note in info.value.__notes__)


def test_call_keeps_the_cause_of_the_error_it_gives_up_on() -> None:
    fake = FakeTime()

    def failing() -> None:
        try:
            raise ConnectionRefusedError("tcp/127.0.0.1:1")
        except OSError as err:
            raise UnavailableError("store down") from err

    with pytest.raises(UnavailableError) as info:
        no_jitter(max_attempts=2).call(failing, clock=fake.clock, sleep=fake.sleep)
    assert isinstance(info.value.__cause__, ConnectionRefusedError)


def test_call_never_sleeps_past_max_time() -> None:
    fake = FakeTime()
    flaky = Flaky(failures=100)
    policy = no_jitter(initial_s=1.0, multiplier=2.0, max_delay_s=100.0, max_time_s=10.0)
    with pytest.raises(UnavailableError):
        policy.call(flaky, clock=fake.clock, sleep=fake.sleep)
    # 1 + 2 + 4 = 7 s slept; the next delay (8 s) would end at 15 s > 10 s, so it gives up.
    assert fake.sleeps == [1.0, 2.0, 4.0]
    assert flaky.calls == 4


def test_call_counts_time_spent_inside_attempts_towards_max_time() -> None:
    fake = FakeTime()

    def slow_failure() -> None:
        fake.now += 4.0  # each attempt itself takes 4 s (e.g. a request timeout)
        raise UnavailableError("timed out")

    policy = no_jitter(initial_s=1.0, multiplier=1.0, max_time_s=9.5)
    with pytest.raises(UnavailableError):
        policy.call(slow_failure, clock=fake.clock, sleep=fake.sleep)
    # attempt (4 s), sleep 1 s, attempt (at 9 s); 9 + 1 > 9.5, so it gives up after two.
    assert fake.sleeps == [1.0]


def test_non_retryable_errors_propagate_at_once() -> None:
    fake = FakeTime()
    flaky = Flaky(failures=5, error=InvalidInputError("bad chunk"))
    with pytest.raises(InvalidInputError, match="bad chunk"):
        no_jitter().call(flaky, clock=fake.clock, sleep=fake.sleep)
    assert flaky.calls == 1
    assert fake.sleeps == []


def test_retry_on_chooses_which_errors_are_transient() -> None:
    fake = FakeTime()
    flaky = Flaky(failures=2, error=TimeoutError("slow"))
    result = no_jitter().call(flaky, retry_on=(TimeoutError,), clock=fake.clock, sleep=fake.sleep)
    assert result == "ok"
    assert flaky.calls == 3


def test_retry_if_retries_only_the_errors_it_accepts() -> None:
    fake = FakeTime()
    locked = Flaky(failures=2, error=OSError("database is locked"))
    only_locked = lambda err: "locked" in str(err)  # noqa: E731
    result = no_jitter().call(
        locked, retry_on=(OSError,), retry_if=only_locked, clock=fake.clock, sleep=fake.sleep
    )
    assert result == "ok"
    assert locked.calls == 3
    assert fake.sleeps == [0.2, 0.4]
    broken = Flaky(failures=2, error=OSError("disk I/O error"))
    with pytest.raises(OSError, match="disk I/O error") as caught:
        no_jitter().call(
            broken, retry_on=(OSError,), retry_if=only_locked, clock=fake.clock, sleep=fake.sleep
        )
    assert broken.calls == 1
    assert fake.sleeps == [0.2, 0.4]  # no sleep for the refused error
    assert not getattr(caught.value, "__notes__", [])  # not a give-up: no note


def test_on_retry_is_told_each_attempt_error_and_delay() -> None:
    fake = FakeTime()
    seen: list[tuple[int, str, float]] = []
    no_jitter(initial_s=0.5).call(
        Flaky(failures=2),
        clock=fake.clock,
        sleep=fake.sleep,
        on_retry=lambda attempt, err, delay: seen.append((attempt, str(err), delay)),
    )
    assert seen == [(1, "backend down", 0.5), (2, "backend down", 1.0)]


def test_seeded_rng_gives_reproducible_delays() -> None:
    policy = RetryPolicy(jitter=0.5)
    first = list(itertools.islice(policy.delays(random.Random(42)), 10))
    second = list(itertools.islice(policy.delays(random.Random(42)), 10))
    assert first == second


def test_from_settings_copies_every_field() -> None:
    settings = RetrySettings(
        initial_s=0.05, multiplier=1.5, max_delay_s=2.0, jitter=0.1, max_time_s=9.0, max_attempts=7
    )
    assert RetryPolicy.from_settings(settings) == RetryPolicy(
        initial_s=0.05, multiplier=1.5, max_delay_s=2.0, jitter=0.1, max_time_s=9.0, max_attempts=7
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"initial_s": 0.0},
        {"multiplier": 0.5},
        {"max_delay_s": -1.0},
        {"jitter": 1.5},
        {"jitter": -0.1},
        {"max_time_s": 0.0},
        {"max_attempts": 0},
    ],
)
def test_invalid_policies_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError, match="invalid retry policy"):
        RetryPolicy(**kwargs)  # type: ignore[arg-type]


def test_policy_is_immutable() -> None:
    policy = RetryPolicy()
    with pytest.raises(AttributeError):
        policy.initial_s = 1.0  # type: ignore[misc]


def test_backoff_grows_then_resets_after_success() -> None:
    backoff = Backoff(no_jitter(initial_s=1.0, multiplier=2.0, max_delay_s=4.0))
    assert [backoff.next_delay() for _ in range(5)] == [1.0, 2.0, 4.0, 4.0, 4.0]
    assert backoff.failures == 5
    backoff.reset()
    assert backoff.next_delay() == 1.0


def test_backoff_jitter_uses_the_given_rng() -> None:
    policy = RetryPolicy(initial_s=1.0, multiplier=2.0, max_delay_s=4.0, jitter=0.5)
    a = Backoff(policy, random.Random(3))
    b = Backoff(policy, random.Random(3))
    delays = [a.next_delay() for _ in range(6)]
    assert delays == [b.next_delay() for _ in range(6)]
    assert all(
        policy.base_delay(n) * 0.5 <= d <= policy.base_delay(n) for n, d in enumerate(delays, 1)
    )
