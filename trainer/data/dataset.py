"""Frame pairs as a torch Dataset and a log-level train/val split.

Samples and their padding collate are :mod:`radarflow.data` (shared with the vehicles).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from torch.utils.data import Dataset

from radarflow.data import BUCKETS, PairSample
from trainer.data.errors import DataError
from trainer.data.logs import LogFiles
from trainer.data.supervision import Supervision, log_samples


class PairDataset(Dataset[PairSample]):
    """Frame pairs held in memory, clouds cut to ``max_points`` (radar gaps left out)."""

    def __init__(self, samples: Iterable[PairSample], max_points: int = BUCKETS[-1]) -> None:
        self.samples = [s.truncated(max_points) for s in samples if not s.gap]
        self.max_points = max_points

    @classmethod
    def from_logs(
        cls, logs: Sequence[LogFiles], supervision: Supervision, max_points: int = BUCKETS[-1]
    ) -> PairDataset:
        """Every pair of ``logs`` with the targets of ``supervision``."""
        return cls((s for f in logs for s in log_samples(f, supervision)), max_points)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> PairSample:
        return self.samples[i]

    def summary(self) -> dict[str, object]:
        """What the dataset holds, for checkpoint manifests."""
        logs = sorted({s.log for s in self.samples})
        points = [len(s.pc1) for s in self.samples]
        return {
            "logs": logs,
            "pairs": len(self.samples),
            "points_mean": float(np.mean(points)) if points else 0.0,
            "labelled_pairs": sum(s.targets is not None for s in self.samples),
        }


def split_by_log(
    logs: Sequence[LogFiles], val_fraction: float, seed: int
) -> tuple[list[LogFiles], list[LogFiles]]:
    """Train and validation logs: whole logs only, never frames of one log on both sides.

    A seeded permutation of the sorted logs; at least one validation log when ``val_fraction``
    is positive and two or more logs exist, and at least one training log always.
    """
    if not logs:
        raise DataError("split_by_log: no logs")
    if not 0.0 <= val_fraction < 1.0:
        raise DataError(f"split_by_log: val_fraction {val_fraction} is not in [0, 1)")
    ordered = sorted(logs, key=lambda f: (f.vehicle, f.log))
    perm = np.random.default_rng(seed).permutation(len(ordered))
    n_val = round(val_fraction * len(ordered))
    if val_fraction > 0 and len(ordered) >= 2:
        n_val = min(max(n_val, 1), len(ordered) - 1)
    val = sorted((ordered[i] for i in perm[:n_val]), key=lambda f: (f.vehicle, f.log))
    train = sorted((ordered[i] for i in perm[n_val:]), key=lambda f: (f.vehicle, f.log))
    return train, val
