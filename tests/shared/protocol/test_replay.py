"""Replay guard: time window, seen nonces, persistence across a restart."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.protocol import ProtocolInputError, ReplayError, ReplayGuard, new_nonce

NOW = 1_700_000_000_000_000_000


def guard(path: Path, now: int = NOW) -> ReplayGuard:
    return ReplayGuard(path / "nonces.sqlite", window_s=300, clock_ns=lambda: now)


def test_a_fresh_request_passes_once_and_its_replay_is_refused(tmp_path: Path) -> None:
    nonce = new_nonce()
    with guard(tmp_path) as g:
        g.check("car-a", nonce, NOW)
        with pytest.raises(ReplayError, match="replayed"):
            g.check("car-a", nonce, NOW)
        g.check("car-b", nonce, NOW)  # nonces are per vehicle


@pytest.mark.parametrize("offset_s", [-301, 301])
def test_a_request_outside_the_window_is_refused(tmp_path: Path, offset_s: int) -> None:
    with guard(tmp_path) as g, pytest.raises(ReplayError, match="window"):
        g.check("car-a", new_nonce(), NOW + offset_s * 10**9)


def test_seen_nonces_survive_a_restart(tmp_path: Path) -> None:
    nonce = new_nonce()
    with guard(tmp_path) as g:
        g.check("car-a", nonce, NOW)
    with guard(tmp_path) as g, pytest.raises(ReplayError):
        g.check("car-a", nonce, NOW)


def test_pruning_forgets_only_what_the_window_refuses_anyway(tmp_path: Path) -> None:
    old, recent = new_nonce(), new_nonce()
    with guard(tmp_path) as g:
        g.check("car-a", old, NOW - 290 * 10**9)
        g.check("car-a", recent, NOW)
    later = NOW + 450 * 10**9  # prunes what is older than NOW - 150 s
    with guard(tmp_path, later) as g:
        g.prune()
        with pytest.raises(ReplayError, match="window"):
            g.check("car-a", old, NOW - 290 * 10**9)
    with guard(tmp_path, NOW + 200 * 10**9) as g, pytest.raises(ReplayError, match="replayed"):
        g.check("car-a", recent, NOW)


@pytest.mark.parametrize(
    ("offset_s", "said"), [(301, r"\+301\.0s ahead of"), (-301, r"-301\.0s behind")]
)
def test_the_window_message_says_how_far_ahead_or_behind_the_request_is(
    tmp_path: Path, offset_s: int, said: str
) -> None:
    with guard(tmp_path) as g, pytest.raises(ReplayError, match=said):
        g.check("car-a", new_nonce(), NOW + offset_s * 10**9)


@pytest.mark.parametrize(
    "ts_ns", [10**400, -(10**400), 2**63, -1], ids=["1e400", "-1e400", "2^63", "-1"]
)
def test_a_timestamp_outside_int64_nanoseconds_is_invalid_not_an_overflow(
    tmp_path: Path, ts_ns: int
) -> None:
    with guard(tmp_path) as g, pytest.raises(ProtocolInputError, match="ts_ns"):
        g.check("car-a", new_nonce(), ts_ns)
