"""RANSAC's minimal draws, many at once, as numpy's generator draws them one at a time.

``np.random.default_rng(seed).choice(n, size, replace=False)`` called ``count`` times costs a
few microseconds of call overhead each (60 draws are most of a scan's ego-velocity estimate).
:func:`minimal_draws` reads the generator's raw 32-bit stream once and replays what ``choice``
does with it (Robert Floyd's sampling, then a Fisher–Yates shuffle of the chosen few, both
with Lemire's bounded integers), so every draw is the one ``choice`` gives:
the same seeds give the same picks (``tests/ego_velocity/test_draws.py`` holds it against
``choice`` itself). Without a rejection in Lemire's method (about one draw in a million) every
draw reads the same number of stream values, so all draws are replayed at once as arrays; a
call that meets a rejection replays its draws one by one.
"""

from __future__ import annotations

import numpy as np

_MASK32 = 0xFFFFFFFF
_FLOYD_MAX = 10_000  # numpy's choice samples by Floyd's method up to here (always for few)


def _uint32s(raw: np.ndarray) -> np.ndarray:
    """The 32-bit outputs of 64-bit outputs ``raw`` as ``next_uint32`` gives them: the low half
    of each, then its high half."""
    halves = np.empty((len(raw), 2), np.uint64)
    halves[:, 0] = raw & np.uint64(_MASK32)
    halves[:, 1] = raw >> np.uint64(32)
    return halves.ravel()


class _Stream:
    """The 32-bit outputs of a PCG64 generator, in the order ``next_uint32`` gives them (the
    low half of each 64-bit output, then its high half)."""

    def __init__(self, seed: int, expected: int) -> None:
        self._bits = np.random.PCG64(seed)
        self._values: list[int] = []
        self._at = 0
        self._more(expected)

    def _more(self, count: int) -> None:
        self._values += _uint32s(self._bits.random_raw((count + 1) // 2)).tolist()

    def next(self) -> int:
        if self._at == len(self._values):
            self._more(max(64, self._at))
        value = self._values[self._at]
        self._at += 1
        return value

    def bounded(self, high: int) -> int:
        """An integer in [0, ``high``] (Lemire's method, as the generator's bounded integers)."""
        if high == 0:
            return 0
        span = high + 1
        m = self.next() * span
        leftover = m & _MASK32
        if leftover < span:
            threshold = (_MASK32 - high) % span
            while leftover < threshold:
                m = self.next() * span
                leftover = m & _MASK32
        return m >> 32


def minimal_draws(seed: int, n: int, count: int, size: int = 3) -> np.ndarray:
    """(``count``, ``size``) int: ``[rng.choice(n, size, replace=False) for _ in
    range(count)]`` with ``rng = np.random.default_rng(seed)``, the same integers."""
    if n > _FLOYD_MAX or size > n or size < 1:
        rng = np.random.default_rng(seed)
        return np.array([rng.choice(n, size, replace=False) for _ in range(count)], int)
    at_once = _draws_at_once(seed, n, count, size)
    if at_once is not None:
        return at_once
    stream = _Stream(seed, count * size)  # about half of what the draws read: read on demand
    rows = [[0] * size for _ in range(count)]
    for row in rows:
        chosen: set[int] = set()
        for i, j in enumerate(range(n - size, n)):
            value = stream.bounded(j)
            if value in chosen:
                value = j
            chosen.add(value)
            row[i] = value
        for i in range(size - 1, 0, -1):
            k = stream.bounded(i)
            row[i], row[k] = row[k], row[i]
    return np.array(rows, int).reshape(count, size)


def _draws_at_once(seed: int, n: int, count: int, size: int) -> np.ndarray | None:
    """:func:`minimal_draws` for ``size <= n <= _FLOYD_MAX`` as array operations over all
    draws; None when a bounded integer would be rejected (then the stream is read otherwise)."""
    floyd = list(range(n - size, n))
    # bounded(0) reads nothing: only Floyd's first bound can be 0 (when n == size)
    highs = np.array([h for h in floyd if h > 0] + list(range(size - 1, 0, -1)), np.uint64)
    per = len(highs)
    values = _uint32s(np.random.PCG64(seed).random_raw((count * per + 1) // 2))
    span = highs + np.uint64(1)
    m = values[: count * per].reshape(count, per) * span
    threshold = (np.uint64(_MASK32) - highs) % span
    if ((m & np.uint64(_MASK32)) < threshold).any():
        return None
    bounded = (m >> np.uint64(32)).astype(np.int64)
    rows = np.zeros((count, size), np.int64)
    column = 0
    for i, j in enumerate(floyd):
        if j > 0:
            value = bounded[:, column]
            column += 1
            taken = (rows[:, :i] == value[:, None]).any(axis=1)
            rows[:, i] = np.where(taken, j, value)
    everyone = np.arange(count)
    for i in range(size - 1, 0, -1):
        k = bounded[:, column]
        column += 1
        held = rows[everyone, i].copy()
        rows[everyone, i] = rows[everyone, k]
        rows[everyone, k] = held
    return rows.astype(int)
