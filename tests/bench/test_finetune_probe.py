"""``bench/finetune_probe.py`` changes one thing of a run's training: L_dyn's targets, the loss
weights or the step size."""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np
import pytest

from radarflow.data import PairSample, PairTargets
from tests.bench.modules import bench_module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("finetune_probe")


def _truthed(bench: ModuleType) -> Any:
    n = 4
    targets = PairTargets(
        T_21=np.eye(4),
        pose_weight=1.0,
        dynamic=np.array([True, True, True, False]),
        seg_valid=np.ones(n, bool),
        dyn_flow=np.full((n, 3), 0.5, np.float32),
        dyn_valid=np.array([True, True, True, False]),
        optical_flow=np.zeros((n, 2), np.float32),
        optical_valid=np.array([True, False, False, False]),
        K=np.eye(3),
        T_cam_radar=np.eye(4),
        confidence=np.ones(n, np.float32),
    )
    pc = np.zeros((n, 5), np.float32)
    sample = PairSample("log", 0, pc, pc, 0.1, targets)
    truth = np.arange(12, dtype=np.float64).reshape(n, 3)
    moving = np.array([True, True, False, False])  # point 2: labelled dynamic, truly static
    return bench_module("mover_fit").Truthed(sample, truth, moving)


def test_dyn_labels_keep_the_tracked_or_the_truly_moving_points(bench: ModuleType) -> None:
    t = _truthed(bench)
    assert bench.relabelled(t, "all", False).targets.dyn_valid.tolist() == [1, 1, 1, 0]
    assert bench.relabelled(t, "tracked", False).targets.dyn_valid.tolist() == [0, 1, 1, 0]
    assert bench.relabelled(t, "moving", False).targets.dyn_valid.tolist() == [1, 1, 0, 0]


def test_truth_replaces_only_the_tracked_movers_labels(bench: ModuleType) -> None:
    t = _truthed(bench)
    flow = bench.relabelled(t, "all", True).targets.dyn_flow
    assert flow[1].tolist() == [3.0, 4.0, 5.0]
    assert np.all(flow[[0, 2, 3]] == 0.5)
    assert np.all(t.sample.targets.dyn_flow == 0.5)  # the sample itself is untouched


def test_batches_shuffle_every_pass_and_repeat_with_the_seed(bench: ModuleType) -> None:
    out = bench.batches(10, 4, 6)
    assert [len(b) for b in out] == [4, 4, 2, 4, 4, 2]
    assert sorted(i for b in out[:3] for i in b) == list(range(10))
    assert sorted(i for b in out[3:] for i in b) == list(range(10))
    assert out == bench.batches(10, 4, 6)


def test_a_loss_override_merges_into_the_runs_config(bench: ModuleType) -> None:
    base = bench.LossConfig().to_dict()
    config = bench.loss_config(base, {"seg_weight": 0.0, "self_supervised": {"smooth_weight": 0}})
    assert config.seg_weight == 0.0
    assert config.self_supervised.smooth_weight == 0.0
    assert config.self_supervised.chamfer_weight == 1.0
    assert config.lambda_opt == base["lambda_opt"]
