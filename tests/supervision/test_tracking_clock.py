"""Tracked movers do not depend on where the clock stood: a log re-timed by any offset (a
vehicle replaying or recording at another wall-clock time) gets the same labels, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np

from supervision.tracking import tracked_pairs
from tests.supervision.test_tracking import EXACT, drive_pairs

# 2026-12-21 20:04:34 UTC in nanoseconds since the epoch: seconds there keep ~0.24 us in a float64.
WALL_CLOCK_NS = 1_797_883_474_934_043_538


def test_tracked_pairs_are_the_same_bits_whatever_the_clock_offset() -> None:
    pairs, T1, T2, v = drive_pairs(optical_on_first=False)
    shifted = [
        dataclasses.replace(p, t1_ns=p.t1_ns + WALL_CLOCK_NS, t2_ns=p.t2_ns + WALL_CLOCK_NS)
        for p in pairs
    ]

    here = tracked_pairs(pairs, T1, T2, v, EXACT, radius_m=2.5)
    later = tracked_pairs(shifted, T1, T2, v, EXACT, radius_m=2.5)

    assert any(np.isfinite(p.dynamic_flow).any() for p in here)
    for a, b in zip(here, later, strict=True):
        assert a.dynamic_flow.tobytes() == b.dynamic_flow.tobytes()
        assert a.point_confidence.tobytes() == b.point_confidence.tobytes()
