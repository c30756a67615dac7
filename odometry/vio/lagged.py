"""Each keyframe's state as the causal window re-solved it up to a fixed lag after its time.

The causal smoother solves its window at every keyframe; a keyframe stays in the window for
``VioParams.window_s`` and is re-solved at each step with the newer keyframes' measurements.
:class:`FixedLagRecorder` keeps, per keyframe, the last of those solves that came at most
``lag_s`` after it (seeded with the state published at its own time), which is what a
fixed-lag smoother with that lag outputs. Nothing here feeds back into the solve.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from odometry.vio.records import LaggedStates

# a keyframe solved this much later than the lag (camera clock jitter) still counts as within it
_SLACK_NS = 1_000_000


class FixedLagRecorder:
    """Per keyframe, the newest window solve at most ``lag_s`` after it."""

    def __init__(self, lag_s: float, t_ns: Sequence[int]) -> None:
        self.lag_s = lag_s
        self._limit_ns = round(lag_s * 1e9) + _SLACK_NS
        self._t_ns = [int(t) for t in t_ns]
        self._states: dict[int, tuple[int, np.ndarray, np.ndarray, gtsam.imuBias.ConstantBias]] = {}

    def published(
        self,
        k: int,
        T_world_body: np.ndarray,
        velocity: np.ndarray,
        bias: gtsam.imuBias.ConstantBias,
    ) -> None:
        """Keyframe ``k``'s state as published at its own time (the lag-0 state)."""
        self._states[k] = (self._t_ns[k], np.asarray(T_world_body), np.asarray(velocity), bias)

    def solved(self, k: int, estimate: gtsam.Values, oldest: int) -> None:
        """The window's solve at keyframe ``k``: every keyframe from ``oldest`` to ``k`` that
        the window holds and that ``k`` is within the lag of takes its state from it."""
        t_k = self._t_ns[k]
        for j in range(k, oldest - 1, -1):
            if t_k - self._t_ns[j] > self._limit_ns:
                break
            if estimate.exists(X(j)):
                self._states[j] = (
                    t_k,
                    estimate.atPose3(X(j)).matrix(),
                    np.asarray(estimate.atVector(V(j))),
                    estimate.atConstantBias(B(j)),
                )

    def states(self, keys: Sequence[int]) -> LaggedStates:
        """The recorded states of ``keys`` (each must have been published)."""
        rows = [self._states[k] for k in keys]
        return LaggedStates(
            lag_s=self.lag_s,
            solved_ns=np.array([r[0] for r in rows], np.int64),
            T_world_body=np.array([r[1] for r in rows]),
            velocity=np.array([r[2] for r in rows]),
            accel_bias=np.array([r[3].accelerometer() for r in rows]),
            gyro_bias=np.array([r[3].gyroscope() for r in rows]),
        )
