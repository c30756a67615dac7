"""When each sensor samples, and what it stamps.

A sensor at rate ``f`` captures at ``k / f + phase`` plus Gaussian jitter (clipped to a quarter
period, so captures stay ordered); the data are simulated at the true capture time. The stamp
written to the log is the capture time, plus a constant offset (the radar's, to emulate missing
radar-camera time calibration). Times are integer nanoseconds; ``capture_s`` is the same instant
in seconds since the log start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Timeline:
    """Capture instants of one sensor."""

    capture_ns: NDArray[np.int64]  # (N,) since the log start
    offset_ns: int = 0
    start_ns: int = 0

    @property
    def capture_s(self) -> NDArray[np.float64]:
        """Capture times in seconds since the log start."""
        return self.capture_ns.astype(np.float64) * 1e-9

    @property
    def stamp_ns(self) -> NDArray[np.int64]:
        """Stamps as written to the log (absolute ns)."""
        return self.start_ns + self.capture_ns + self.offset_ns

    def __len__(self) -> int:
        return len(self.capture_ns)


def timeline(
    rate_hz: float,
    seconds: float,
    jitter_ns: int,
    rng: np.random.Generator,
    *,
    start_ns: int,
    phase_s: float = 0.0,
    offset_ns: int = 0,
    extra: int = 0,
) -> Timeline:
    """Captures in ``[0, seconds)``, plus ``extra`` more after the end (for look-ahead)."""
    n = int(np.ceil((seconds - phase_s) * rate_hz - 1e-9)) + extra
    period_ns = 1e9 / rate_hz
    nominal = np.round((np.arange(n) / rate_hz + phase_s) * 1e9).astype(np.int64)
    jitter = (
        np.clip(rng.normal(0.0, jitter_ns, n), -period_ns / 4, period_ns / 4) if jitter_ns else 0
    )
    capture = nominal + np.round(jitter).astype(np.int64)
    return Timeline(np.maximum(capture, 0), offset_ns, start_ns)
