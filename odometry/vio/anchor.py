"""The causal window's velocity anchor: everything measured so far, solved as one batch.

Without Doppler nothing in a 2 s window at cruise fixes the visual scale, and the window's
marginal prior (the Gaussian left where its oldest keyframe leaves) carries the scale it had
then: on development car drives the causal VIO's speed walked to 1.1-1.2 times the truth's
and did not come back under acceleration, while the same factors solved over the whole log
held it within 2 %. Weakening that prior (forgetting some of its information at each step,
or only its velocity's or accelerometer bias's) let the scale walk further: the scale needs the
long memory, not less of it. So every ``VioParams.window_anchor_interval_s`` the window's
keyframe graph is solved from its first keyframe to the newest one (every factor the causal
sweep has kept, landmarks that reproject badly left out, ``VisualInertialGraph.pruned``),
a few Levenberg–Marquardt iterations from the previous such solve and the window's estimate,
and the newest keyframe's velocity from that solve goes into the window as a prior. It uses no
datum later than the newest keyframe, so the odometer stays causal; the prior enters the
window only (the whole-log graph never sees it), so no anchor feeds the next one. The batch
holds the window's own factors: landmarks the window never held, or rejected as outliers, are
left out (with them the batch's speed on development car 11 smoke was 1.17 of the truth's at
35 s, without them 1.08; the window's own 0.955). Opt-in: on the development drives it removed
the scale walk and halved the VIO's RTE but not its ATE, and raised fused/VIO
(``odometry.pipeline.causal.CAUSAL_ANCHOR_INTERVAL_S``).
"""

from __future__ import annotations

import gtsam
import numpy as np

# The first anchor waits this long after the first keyframe (s): the start's own window (a
# moving start aligns vision and IMU over its first seconds) has to have settled.
ANCHOR_AFTER_S = 5.0


def past_solve(
    graph: gtsam.NonlinearFactorGraph, start: gtsam.Values, iterations: int
) -> gtsam.Values | None:
    """``graph`` (every factor so far) solved from ``start`` by ``iterations`` damped
    Levenberg–Marquardt iterations (as the hindsight solve starts); None where it fails."""
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(iterations)
    lm.setlambdaInitial(1e-2)
    lm.setlambdaLowerBound(1e-3)
    try:
        return gtsam.LevenbergMarquardtOptimizer(graph, start, lm).optimize()
    except RuntimeError:  # an indeterminate system: no anchor this time
        return None


def velocity_prior(key: int, velocity: np.ndarray, sigma: float) -> gtsam.NonlinearFactor:
    """The anchor's factor: the world velocity of ``key`` held to ``velocity`` (m/s)."""
    noise = gtsam.noiseModel.Isotropic.Sigma(3, sigma)
    return gtsam.PriorFactorVector(key, np.asarray(velocity, float), noise)
