"""The one-dimensional search both estimators share: a shift that minimises residuals.

A residual function maps a candidate offset (ns) to per-sample residual blocks, already whitened.
The search scans the bound on a coarse grid with a robust cost (the median of the blocks'
squared norms, which ignores a minority of bad samples), keeps the samples consistent with the
best shift and weighs each residual component by its robust spread there, then scans again with
the sum of squares of the kept samples and refines: a fine grid and a parabola through the three
lowest points.
The standard error comes from the Gauss-Newton curvature at the minimum, inflated for
residuals that are correlated from one sample to the next; where the samples' times are given,
it is at least the block (sandwich) estimate: the spread of the gradient summed over blocks of
``block_s`` seconds, which sees a reference error that drifts over seconds and follows the signal
(the lag-one inflation sees only neighbouring samples).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from odometry.timing.records import OffsetEstimate

Residuals = Callable[[float, np.ndarray | None], np.ndarray]

COARSE_STEP_NS = 1_000_000.0
FINE_STEP_NS = 100_000.0
_OUTLIER_FACTOR = 9.0  # squared-norm cut: 9 × the median (about 3 σ for a block's norm)
#: seconds per block of the standard error's block estimate: the radar offset's reference, the
#: VIO's velocity, drifts over seconds (chosen on development drives urban-car 32-35,
#: campus-drone 42-46: 1 s blocks still claimed 1.3 ms on urban-car 32, 3.9 ms off; 2-5 s say
#: 1.7-2.0 ms)
BLOCK_S = 3.0


@dataclass(frozen=True)
class ShiftFit:
    """The refined shift, its standard error, the samples kept and whether it is on the bound."""

    shift_ns: float
    std_ns: float
    inliers: np.ndarray
    on_bound: bool

    def estimate(self, excitation: float, max_std_ns: float) -> OffsetEstimate:
        """The fit as an :class:`OffsetEstimate`: observable unless its minimum is on the bound
        or its standard error is above ``max_std_ns``."""
        reason = ""
        if self.on_bound:
            reason = "the best offset is on the search bound"
        elif not self.std_ns <= max_std_ns:
            reason = f"standard error {self.std_ns / 1e6:.2f} ms above {max_std_ns / 1e6:.2f} ms"
        samples = int(self.inliers.sum())
        return OffsetEstimate(
            round(self.shift_ns), self.std_ns, not reason, samples, excitation, reason
        )


def fit_shift(
    residuals: Residuals,
    bound_ns: float,
    nuisance: int = 0,
    times_s: np.ndarray | None = None,
    block_s: float = BLOCK_S,
) -> ShiftFit:
    """Minimise ``residuals(shift, keep)`` over ``[-bound_ns, bound_ns]``.

    ``residuals(shift, keep)`` returns (n, d) blocks for the samples in ``keep`` (a bool mask
    over all samples; None: all). ``nuisance`` counts parameters profiled out inside it (the gyro
    bias), for the degrees of freedom of the standard error. ``times_s`` (n,), the samples'
    times, turns on the block estimate of the standard error over ``block_s`` seconds.
    """
    grid = np.arange(-bound_ns, bound_ns + 0.5 * COARSE_STEP_NS, COARSE_STEP_NS)
    robust = np.array([np.median(_sq(residuals(float(s), None))) for s in grid])
    best = int(np.argmin(robust))
    on_bound = best in (0, len(grid) - 1)
    sq = _sq(residuals(float(grid[best]), None))
    inliers = sq <= _OUTLIER_FACTOR * max(float(np.median(sq)), 1e-300)
    scale = _column_scale(residuals(float(grid[best]), inliers))

    def weighed(shift: float, keep: np.ndarray | None) -> np.ndarray:
        return residuals(shift, keep) / scale

    ssq = np.array([_sq(weighed(float(s), inliers)).sum() for s in grid])
    best = int(np.argmin(ssq))
    on_bound = on_bound or best in (0, len(grid) - 1)
    lo = max(float(grid[best]) - COARSE_STEP_NS, -bound_ns)
    hi = min(float(grid[best]) + COARSE_STEP_NS, bound_ns)
    fine = np.arange(lo, hi + 0.5 * FINE_STEP_NS, FINE_STEP_NS)
    cost = np.array([_sq(weighed(float(s), inliers)).sum() for s in fine])
    shift = _parabola_min(fine, cost)
    std = _standard_error(weighed, shift, inliers, nuisance)
    if times_s is not None:
        kept = np.asarray(times_s, float)[inliers]
        std = max(std, _block_error(weighed, shift, inliers, kept, block_s))
    return ShiftFit(shift, std, inliers, on_bound)


def _column_scale(r: np.ndarray) -> np.ndarray:
    """Robust spread (MAD) of each residual component, so that each is weighed by its noise."""
    flat = r.reshape(len(r), -1)
    mad = 1.4826 * np.median(np.abs(flat - np.median(flat, axis=0)), axis=0)
    return np.asarray(np.maximum(mad, 1e-12 + 1e-6 * mad.max())).reshape((1, *r.shape[1:]))


def _sq(r: np.ndarray) -> np.ndarray:
    return np.asarray((r.reshape(len(r), -1) ** 2).sum(axis=1))


def _parabola_min(x: np.ndarray, y: np.ndarray) -> float:
    """The vertex of the parabola through the lowest grid point and its neighbours."""
    k = int(np.argmin(y))
    if k == 0 or k == len(y) - 1:
        return float(x[k])
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    denom = y0 - 2 * y1 + y2
    if denom <= 0:
        return float(x[k])
    step = x[k + 1] - x[k]
    return float(x[k] + 0.5 * step * (y0 - y2) / denom)


def _standard_error(residuals: Residuals, shift: float, keep: np.ndarray, nuisance: int) -> float:
    r = residuals(shift, keep).ravel()
    h = FINE_STEP_NS
    jac = (residuals(shift + h, keep).ravel() - residuals(shift - h, keep).ravel()) / (2 * h)
    dof = len(r) - 1 - nuisance
    info = float(jac @ jac)
    if dof <= 0 or info <= 0:
        return float("inf")
    blocks = residuals(shift, keep)
    return float(np.sqrt(float(r @ r) / dof / info * _correlation_inflation(blocks)))


def _block_error(
    residuals: Residuals, shift: float, keep: np.ndarray, times_s: np.ndarray, block_s: float
) -> float:
    """The sandwich standard error with the gradient summed over blocks of ``block_s`` seconds:
    ``sqrt(K/(K-1) Σ_b g_b²) / Σ J²``, ``g_b = Σ_{k in b} J_k · r_k``. On development drive
    urban-car 32 the curvature claimed 0.74 ms where the radar's estimate was 3.9 ms off (the
    VIO's velocity error drifting with the car's speed); 3 s blocks say 2.0 ms."""
    r = residuals(shift, keep)
    h = FINE_STEP_NS
    jac = (residuals(shift + h, keep) - residuals(shift - h, keep)) / (2 * h)
    flat_r, flat_j = r.reshape(len(r), -1), jac.reshape(len(jac), -1)
    info = float((flat_j * flat_j).sum())
    block = np.floor((times_s - times_s.min()) / block_s).astype(np.int64)
    sums = np.bincount(block, (flat_j * flat_r).sum(axis=1))
    k = int(np.count_nonzero(np.bincount(block)))
    if k < 2 or info <= 0:
        return float("inf")
    return float(np.sqrt(k / (k - 1) * float(sums @ sums)) / info)


def _correlation_inflation(r: np.ndarray) -> float:
    """``(1 + ρ) / (1 − ρ)``, with ρ ≥ 0 the lag-one autocorrelation of the residuals in sample
    order: the variance factor of a mean of AR(1) samples. Slowly drifting reference errors (the
    VIO's velocity) make neighbouring residuals alike, and without it the standard error
    claimed 0.56 ms where development drive urban-car 32's radar estimate was 5.2 ms off."""
    flat = r.reshape(len(r), -1)
    if len(flat) < 3:
        return 1.0
    c = flat - flat.mean(axis=0)
    rho = float((c[1:] * c[:-1]).sum() / max(float((c * c).sum()), 1e-300))
    rho = min(max(rho, 0.0), 0.95)
    return (1.0 + rho) / (1.0 - rho)
