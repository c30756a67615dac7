"""An indeterminate causal window step (the smoke drives' restarts) is solved again with weak
priors on the window's states, so the window keeps its keyframes, landmarks and velocity
instead of restarting empty; the hindsight sweep restarts as it always did."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, L, V, X

from odometry.vio import FeatureFrame, VioParams
from odometry.vio.graph import VisualInertialGraph
from tests.labeler.synthetic import T_BODY_CAMERA


def _window_with_a_blind_landmark(causal: bool) -> tuple[VisualInertialGraph, gtsam.Values]:
    """Six keyframes at 5 m/s held by priors, in a 0.25 s window; at the second a landmark
    enters seen only from behind its camera (a view that gives it no information), so the
    window's linear system is indeterminate once that keyframe leaves it."""
    graph = VisualInertialGraph(VioParams(causal_output=causal, window_s=0.25), T_BODY_CAMERA)
    tight6 = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    tight3 = gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)
    empty = np.zeros(0, np.int64), np.zeros((0, 2))
    estimate = gtsam.Values()
    for k in range(6):
        T = np.eye(4)
        T[0, 3] = 0.5 * k
        t_s = 0.1 * k
        graph.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(T), tight6))
        graph.add(gtsam.PriorFactorVector(V(k), np.array([5.0, 0.0, 0.0]), tight3))
        graph.add(gtsam.PriorFactorConstantBias(B(k), gtsam.imuBias.ConstantBias(), tight6))
        graph.insert(X(k), gtsam.Pose3(T), t_s)
        graph.insert(V(k), np.array([5.0, 0.0, 0.0]), t_s)
        graph.insert(B(k), gtsam.imuBias.ConstantBias(), t_s)
        if k == 1:
            graph.insert(L(0), np.array([-30.0, 0.0, 0.0]), t_s)  # behind every camera
            graph.landmark_views[0] = []
            graph._project(0, k, np.zeros(2), True)
        graph.observe(k, t_s, FeatureFrame(k * 100_000_000, *empty), {})
        estimate = graph.update()
    return graph, estimate


def test_an_indeterminate_causal_step_is_solved_again_and_the_window_keeps_its_keyframes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr("odometry.vio.graph.CAUSAL_STEADYING_SCALE", 1.0)
    graph, estimate = _window_with_a_blind_landmark(causal=True)
    assert graph.steadied == 1
    assert graph.restarts == 0
    assert estimate.exists(X(4))  # the window was not emptied
    assert estimate.exists(X(5))
    assert np.allclose(estimate.atVector(V(5)), [5.0, 0.0, 0.0], atol=1e-6)


def test_without_steadying_the_causal_window_restarts_empty(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr("odometry.vio.graph.CAUSAL_STEADYING_SCALE", 0.0)
    graph, _ = _window_with_a_blind_landmark(causal=True)
    assert graph.steadied == 0
    assert graph.restarts == 1


def test_the_hindsight_sweep_restarts_as_before(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("odometry.vio.graph.CAUSAL_STEADYING_SCALE", 1.0)
    graph, _ = _window_with_a_blind_landmark(causal=False)
    assert graph.steadied == 0
    assert graph.restarts == 1
