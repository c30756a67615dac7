"""Replay of simulated VISC batches during real fine-tuning, against forgetting.

Each real step also takes one batch of labelled simulated pairs (``visc label`` output, the
``visc`` supervision of ``visc train flow``) and adds ``weight ·`` its VISC loss. The batches
walk a seeded permutation of the samples, a new one each pass, so every sample is replayed once
per pass and the same seed replays the same batches.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trainer.data import Batch, PairSample, collate


class ReplayStream:
    """Batches of ``batch_size`` samples cycled through seeded permutations of ``samples``."""

    def __init__(self, samples: Sequence[PairSample], batch_size: int, seed: int) -> None:
        if not samples:
            raise ValueError("ReplayStream: no simulated samples to replay")
        if batch_size < 1:
            raise ValueError(f"ReplayStream: batch_size {batch_size} < 1")
        self.samples = list(samples)
        self.batch_size = batch_size
        self._rng = np.random.default_rng(seed)
        self._order: list[int] = []

    def next_indices(self) -> list[int]:
        """Indices of the next batch (a new permutation is appended when the current runs out)."""
        while len(self._order) < self.batch_size:
            self._order += self._rng.permutation(len(self.samples)).tolist()
        idx, self._order = self._order[: self.batch_size], self._order[self.batch_size :]
        return idx

    def next_batch(self) -> Batch:
        """The next padded batch."""
        return collate([self.samples[i] for i in self.next_indices()])
