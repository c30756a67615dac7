"""RANSAC's minimal draws replay numpy's ``choice`` without replacement exactly."""

from __future__ import annotations

import numpy as np
import pytest

from ego_velocity.draws import _draws_at_once, _Stream, minimal_draws


def _choices(seed: int, n: int, count: int, size: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([rng.choice(n, size, replace=False) for _ in range(count)], int)


@pytest.mark.parametrize("n", [3, 4, 5, 7, 16, 100, 257, 4097, 10_000, 10_001, 65_536])
def test_minimal_draws_are_the_generators_choices_for_any_scan_size(n: int) -> None:
    for seed in range(60):
        assert np.array_equal(minimal_draws(seed, n, 60), _choices(seed, n, 60, 3))


@pytest.mark.parametrize("size", [1, 2, 4, 5])
def test_minimal_draws_of_other_sizes_are_the_generators_choices(size: int) -> None:
    for seed in range(30):
        for n in (size, size + 1, 50, 3000):
            assert np.array_equal(minimal_draws(seed, n, 20, size), _choices(seed, n, 20, size))


def test_many_draws_read_the_stream_on_as_they_need_it() -> None:
    assert np.array_equal(minimal_draws(7, 5, 2000), _choices(7, 5, 2000, 3))


def test_the_streams_bounded_integers_are_the_generators_rejections_included() -> None:
    # near 2**32 most first tries are rejected: the rare path of small ranges, exercised
    for high in (1, 2, 99, 3_000_000_000, 4_294_967_294):
        stream = _Stream(11, 4)
        got = [stream.bounded(high) for _ in range(500)]
        want = np.random.default_rng(11).integers(0, high, size=500, endpoint=True)
        assert got == want.tolist()


def test_no_draws_is_an_empty_array_of_draws() -> None:
    assert minimal_draws(0, 10, 0).shape == (0, 3)


@pytest.mark.parametrize(("seed", "n"), [(1056, 10_000), (3367, 9_999), (7226, 7_919)])
def test_a_call_that_meets_a_rejection_replays_its_draws_one_by_one_the_same(
    seed: int, n: int
) -> None:
    assert _draws_at_once(seed, n, 60, 3) is None  # these seeds meet one (found by search)
    assert np.array_equal(minimal_draws(seed, n, 60), _choices(seed, n, 60, 3))
