"""The realism report: per-quantity distances between real frames and one or more simulated sets.

For each quantity of :data:`~sim.realism.quantities.QUANTITIES`: the 1-D Wasserstein distance
(in the quantity's unit) and the two-sample KS statistic between the real and the simulated
samples, with both sides' 5/50/95 percentiles. The JSON form carries a schema version.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from sim.realism.distances import ks_statistic, wasserstein_1d
from sim.realism.frames import FrameSet
from sim.realism.quantities import QUANTITIES, FloatArray, samples

SCHEMA_VERSION = 1
PERCENTILES = (5.0, 50.0, 95.0)


@dataclass(frozen=True)
class SetSummary:
    """A frame set in a report: its name, frames, points and what its intensity column is."""

    name: str
    frames: int
    points: int
    intensity: str


@dataclass(frozen=True)
class QuantityDistance:
    """One quantity's distances, percentiles and sample sizes (NaN distances: a side is empty)."""

    key: str
    unit: str
    wasserstein: float
    ks: float
    real_percentiles: tuple[float, ...]
    sim_percentiles: tuple[float, ...]
    real_n: int
    sim_n: int


@dataclass(frozen=True)
class Comparison:
    """One simulated set against the real one."""

    sim: SetSummary
    rows: tuple[QuantityDistance, ...]

    def row(self, key: str) -> QuantityDistance:
        """The row of quantity ``key``."""
        return next(r for r in self.rows if r.key == key)


@dataclass(frozen=True)
class RealismReport:
    """Real frames against each simulated set, in the order given."""

    real: SetSummary
    comparisons: tuple[Comparison, ...]
    schema_version: int = SCHEMA_VERSION

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (NaN becomes None)."""
        cleaned = _clean(asdict(self))
        return cleaned if isinstance(cleaned, dict) else {}


def _clean(value: object) -> object:
    if isinstance(value, float):
        return None if not np.isfinite(value) else value
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def _summary(frames: FrameSet) -> SetSummary:
    points = int(sum(len(f) for f in frames.frames))
    return SetSummary(frames.name, len(frames.frames), points, frames.intensity)


def _percentiles(x: FloatArray) -> tuple[float, ...]:
    if len(x) == 0:
        return tuple(float("nan") for _ in PERCENTILES)
    return tuple(float(v) for v in np.percentile(x, PERCENTILES))


def _rows(real: dict[str, FloatArray], sim: dict[str, FloatArray]) -> tuple[QuantityDistance, ...]:
    rows = []
    for q in QUANTITIES:
        a, b = real[q.key], sim[q.key]
        both = len(a) > 0 and len(b) > 0
        rows.append(
            QuantityDistance(
                q.key,
                q.unit,
                wasserstein_1d(a, b) if both else float("nan"),
                ks_statistic(a, b) if both else float("nan"),
                _percentiles(a),
                _percentiles(b),
                len(a),
                len(b),
            )
        )
    return tuple(rows)


def compare(real: FrameSet, sims: Sequence[FrameSet]) -> RealismReport:
    """Distances of each simulated set's quantities from the real set's."""
    real_samples = samples(real)
    return RealismReport(
        _summary(real),
        tuple(Comparison(_summary(s), _rows(real_samples, samples(s))) for s in sims),
    )


def _p(values: tuple[float, ...]) -> str:
    return "/".join("-" if not np.isfinite(v) else f"{v:.1f}" for v in values)


def table(report: RealismReport) -> str:
    """A Markdown table: per quantity, the real percentiles and each set's W, KS, percentiles.

    With two or more simulated sets, a last column gives the first set's Wasserstein distance
    over the last one's (how many times closer to the real frames the last set is).
    """
    comps = report.comparisons
    head = ["quantity", "real p5/50/95"]
    for k in range(len(comps)):
        head += [f"W [{k + 1}]", f"KS [{k + 1}]", f"p5/50/95 [{k + 1}]"]
    if len(comps) >= 2:
        head.append("W [1]/[last]")
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for q in QUANTITIES:
        first = comps[0].row(q.key) if comps else None
        cells = [f"{q.key} ({q.unit})", _p(first.real_percentiles) if first else "-"]
        for c in comps:
            r = c.row(q.key)
            cells += [f"{r.wasserstein:.3g}", f"{r.ks:.3f}", _p(r.sim_percentiles)]
        if len(comps) >= 2:
            w0, w1 = comps[0].row(q.key).wasserstein, comps[-1].row(q.key).wasserstein
            cells.append(f"{w0 / w1:.1f}x" if w1 > 0 else "-")
        lines.append("| " + " | ".join(cells) + " |")
    sets = [f"real: {report.real.name} ({report.real.frames} frames, {report.real.points} points)"]
    sets += [
        f"[{k + 1}]: {c.sim.name} ({c.sim.frames} frames, {c.sim.points} points)"
        for k, c in enumerate(comps)
    ]
    return "\n".join([*sets, "", *lines])
