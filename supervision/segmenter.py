"""Image segmenters for the dynamic mask: a pluggable protocol and an oracle for ablations.

The paper uses Segment Anything; here a :class:`Segmenter` is anything that turns a camera
frame into a boolean "moving object" mask. :class:`OracleSegmenter` reads the simulator's true
masks: labels made with it are flagged (its ``name`` enters the shard's config hash) and serve
ablations only, never the fleet's training data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np


class Segmenter(Protocol):
    """Makes a moving-object mask for one camera frame."""

    name: str

    def mask(self, t_ns: int, image: np.ndarray) -> np.ndarray | None:
        """(H, W) bool mask of moving objects in the image taken at ``t_ns``, or None."""
        ...


class OracleSegmenter:
    """The simulator's true dynamic masks (``<log>.gt.npz``), by nearest camera stamp."""

    name = "oracle"

    def __init__(self, truth_path: Path | str, max_gap_ns: int = 5_000_000) -> None:
        from shared.truth import load_truth  # truth is read only for this flagged oracle

        self._truth = load_truth(truth_path)
        self._t = np.asarray(self._truth["camera_t_ns"], np.int64)
        self._max_gap_ns = max_gap_ns

    def mask(self, t_ns: int, image: np.ndarray) -> np.ndarray | None:
        if self._t.size == 0:
            return None
        k = int(np.argmin(np.abs(self._t - t_ns)))
        if abs(int(self._t[k]) - t_ns) > self._max_gap_ns:
            return None
        return self._truth.dynamic_mask(k)
