"""What an import wrote, and what it had to drop or could not find."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class GroundTruth:
    """A source's reference trajectory: body (IMU) poses in its world frame."""

    t_ns: np.ndarray  # (N,) int64
    T_world_body: np.ndarray  # (N, 4, 4)


@dataclass(frozen=True)
class ImportReport:
    """The outcome of one import.

    Attributes:
        source: the source path as given.
        format: the format it was read as.
        out: the log written.
        sources: output role to the source topic (or folder) it came from.
        counts: messages written per output topic.
        dropped: messages or points left out, by reason (``imu:out_of_order``,
            ``radar:non_finite_points``, ...).
        notes: what the reader should know (missing streams, assumed values).
        truth: the source's ground truth, when it has one.
        start_ns: first log time written.
        end_ns: last log time written.
    """

    source: str
    format: str
    out: str
    sources: dict[str, str]
    counts: dict[str, int]
    dropped: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    truth: GroundTruth | None = None
    start_ns: int = 0
    end_ns: int = 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def to_json(self) -> dict[str, object]:
        """A JSON-able summary (the truth as its sample count)."""
        return {
            "source": self.source,
            "format": self.format,
            "out": self.out,
            "sources": self.sources,
            "counts": self.counts,
            "dropped": self.dropped,
            "notes": self.notes,
            "truth_poses": 0 if self.truth is None else len(self.truth.t_ns),
            "duration_s": round(self.duration_s, 6),
        }
