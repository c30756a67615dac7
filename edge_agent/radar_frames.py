"""Radar frames as the vehicle's model sees them, live or from the spool's recorded segments.

:func:`clean_cloud` and :func:`subsample` are the one preprocessing of a radar cloud before the
model (live inference in :mod:`edge_agent.inference` and local training in
:mod:`edge_agent.local_training` both use them). :func:`spool_pairs` reads consecutive radar
frames from the MCAP segments in the spool's ``ready/`` folder, newest segment first, as
:class:`RadarPair` s — the training data of a federated round, which never leaves the vehicle.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge_agent.spool import Spool
from shared.logs import LogError, RadarFrame, TopicNames, iter_messages

#: Clouds above this many points are subsampled (evenly) to bound the edge's latency.
MAX_POINTS = 1024
#: Frames with fewer points are skipped: too little to estimate motion from, and a failure on
#: them must not count against the model (a failing inference rolls the model back).
MIN_POINTS = 3
#: Consecutive frames further apart than this (s) are not paired: a gap in the recording.
MAX_PAIR_GAP_S = 0.5


@dataclass(frozen=True)
class RadarPair:
    """Two consecutive radar frames (N, 5) and their times; ``seq`` numbers the pair."""

    seq: int
    t1_ns: int
    t2_ns: int
    pc1: np.ndarray
    pc2: np.ndarray

    @property
    def dt_s(self) -> float:
        """The frame interval in seconds."""
        return (self.t2_ns - self.t1_ns) * 1e-9


def clean_cloud(points: np.ndarray) -> np.ndarray:
    """``points`` (N, 5) as float32 with NaN (a field the radar lacks) and inf replaced by 0."""
    return np.nan_to_num(np.asarray(points, dtype=np.float32))


def subsample(cloud: np.ndarray) -> np.ndarray:
    """At most :data:`MAX_POINTS` points of ``cloud``, evenly spread over its order."""
    if len(cloud) <= MAX_POINTS:
        return cloud
    return cloud[np.linspace(0, len(cloud) - 1, MAX_POINTS).astype(int)]


def pair_frames(
    frames: Iterable[tuple[int, np.ndarray]], max_gap_s: float = MAX_PAIR_GAP_S
) -> Iterator[RadarPair]:
    """Consecutive usable frames ``(t_ns, points)`` (in time order) as model-ready pairs.

    Frames with fewer than :data:`MIN_POINTS` points are skipped; two frames are paired only if
    the second is later by at most ``max_gap_s``.
    """
    last: tuple[int, np.ndarray] | None = None
    seq = 0
    for t_ns, points in frames:
        cloud = clean_cloud(points)
        if len(cloud) < MIN_POINTS:
            continue
        cloud = subsample(cloud)
        if last is not None and 0 < t_ns - last[0] <= max_gap_s * 1e9:
            seq += 1
            yield RadarPair(seq, last[0], t_ns, last[1], cloud)
        last = (t_ns, cloud)


def log_pairs(path: Path, radar_topic: str) -> list[RadarPair]:
    """The radar pairs of one MCAP log (only its radar topic is decoded)."""
    records = (m.record for m in iter_messages(path, [radar_topic]))
    frames = ((r.t_ns, r.points) for r in records if isinstance(r, RadarFrame))
    return list(pair_frames(frames))


@dataclass(frozen=True)
class SpoolPairs:
    """Pairs read from the spool, the logs they came from, and the logs that could not be read."""

    pairs: list[RadarPair]
    logs: list[str]
    unreadable: dict[str, str]


def spool_pairs(spool: Spool, topics: TopicNames | None = None, limit: int = 256) -> SpoolPairs:
    """Up to ``limit`` radar pairs from the spool's finished logs, newest log first.

    Pairs never span two segments. A log that cannot be read (cut, corrupt, removed by the
    deleter meanwhile) is skipped and named in ``unreadable``.
    """
    radar_topic = (topics or TopicNames()).radar
    states = sorted(spool.entries(), key=lambda s: (s.created_ns, s.log), reverse=True)
    pairs: list[RadarPair] = []
    used: list[str] = []
    unreadable: dict[str, str] = {}
    for state in states:
        if len(pairs) >= limit:
            break
        try:
            found = log_pairs(spool.mcap_path(state.log), radar_topic)
        except (LogError, OSError) as err:
            unreadable[state.log] = str(err)
            continue
        if found:
            pairs.extend(found[: limit - len(pairs)])
            used.append(state.log)
    return SpoolPairs(pairs, used, unreadable)
