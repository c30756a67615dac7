"""``bench/mover_fit.py`` measures a model's coarse flow on the truly moving points against their
labels, and which way each loss term pulls those points."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest
import torch

from radarflow.data import PairSample, PairTargets, collate
from radarflow.losses import VISCObjective
from radarflow.model import ModelConfig, build_model
from tests.bench.modules import bench_module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("mover_fit")


def _sample(n: int, dyn: list[bool], optical: list[bool], label: np.ndarray) -> PairSample:
    rng = np.random.default_rng(1)
    pc1 = (rng.normal(size=(n, 5)) * 4).astype(np.float32)
    pc2 = pc1.copy()
    pc2[:, 0] += 0.5
    targets = PairTargets(
        T_21=np.eye(4),
        pose_weight=1.0,
        dynamic=np.array(dyn),
        seg_valid=np.ones(n, bool),
        dyn_flow=label.astype(np.float32),
        dyn_valid=np.array(dyn),
        optical_flow=np.zeros((n, 2), np.float32),
        optical_valid=np.array(optical),
        K=np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]]),
        T_cam_radar=np.eye(4),
        confidence=np.ones(n, np.float32),
    )
    return PairSample("log", 0, pc1, pc2, 0.1, targets)


def test_a_label_origin_is_optical_radar_or_none(bench: ModuleType) -> None:
    s = _sample(4, [True, True, False, False], [True, False, True, False], np.zeros((4, 3)))
    assert bench.origin_of(s).tolist() == [0, 1, 2, 2]
    assert bench.origin_of(PairSample("log", 0, s.pc1, s.pc2, 0.1)).tolist() == [2] * 4


def test_the_figures_of_a_point_split_its_error_and_its_own_motion(bench: ModuleType) -> None:
    acc = bench.Acc()
    xyz = np.array([[10.0, 0.0, 0.0]])
    rigid = np.array([[-1.0, 0.0, 0.0]])
    truth = np.array([[-1.0, 2.0, 0.0]])  # moves 2 m across the line of sight
    coarse = np.array([[-0.7, 1.6, 0.0]])  # 0.3 m radial and 0.4 m tangential short
    label = np.array([[-1.0, 2.0, 1.0]])
    acc.add(coarse, label, truth, xyz, np.array([True]), np.array([0.5]), rigid)
    r = acc.means()
    assert r["points"] == 1
    assert r["static_share"] == 1.0
    assert r["confidence"] == 0.5
    assert r["coarse_vs_truth_m"] == pytest.approx(0.5)
    assert r["coarse_radial_m"] == pytest.approx(0.3)
    assert r["coarse_tangential_m"] == pytest.approx(0.4)
    assert r["label_vs_truth_m"] == pytest.approx(1.0)
    assert r["label_tangential_m"] == pytest.approx(1.0)
    assert r["coarse_vs_label_m"] == pytest.approx(float(np.linalg.norm([0.3, 0.4, 1.0])))
    assert r["own_motion_m"] == pytest.approx(2.0)
    assert r["coarse_along_own_m"] == pytest.approx(1.6)


def test_l_dyn_pulls_only_its_labelled_point_and_towards_its_label(bench: ModuleType) -> None:
    torch.manual_seed(0)
    config = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)
    model = build_model(config).train()
    n = 12
    label = np.zeros((n, 3))
    label[3] = [1.0, -2.0, 0.5]
    dyn = [i == 3 for i in range(n)]
    batch = collate([_sample(n, dyn, [False] * n, label)])
    objective = VISCObjective()
    steps = bench.term_steps(model, objective, batch, True)
    assert set(steps.terms) == {"dyn", "opt", "chamfer", "smooth", "radial", "trans", "seg"}
    down = steps.head["dyn"][0, :n]
    assert np.abs(np.delete(down, 3, axis=0)).max() == 0.0
    towards = label[3] - steps.out.coarse_flow[0, 3].detach().double().numpy()
    cos = down[3] @ towards / (np.linalg.norm(down[3]) * np.linalg.norm(towards))
    assert cos == pytest.approx(1.0)
    assert steps.param_norm["dyn"] > 0
    assert steps.terms["dyn"] == pytest.approx(float((towards**2).sum()), rel=1e-5)
    without = bench.term_steps(model, objective, batch, False)
    assert without.head == {}
    assert without.param_norm == {}
    assert without.terms["dyn"] == pytest.approx(steps.terms["dyn"])
