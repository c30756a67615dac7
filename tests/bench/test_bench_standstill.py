"""``bench/bench_standstill.py`` splits a model's rigid speed and segmentation by the truth's
speed, and compares four settings of the same weights."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest
import torch

from radarflow.model import ModelConfig, build_model, inference_name, refined_inference
from tests.bench.modules import bench_module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("bench_standstill")


def test_the_summary_takes_medians_over_slow_and_fast_pairs(bench: ModuleType) -> None:
    speed = np.array([0.0, 0.5, 5.0, 6.0, 7.0])
    rows = np.array(
        [[1.0, 0.1, 0.2], [0.5, 0.3, 0.4], [5.5, 0.9, 1.0], [6.0, 0.8, 0.9], [8.0, 0.7, 0.8]]
    )
    out = bench.summary(speed, rows, 1.0)
    assert out["slow pairs"] == 2
    assert out["fast pairs"] == 3
    assert out["slow speed error m/s"] == pytest.approx(0.5)  # |1 - 0|, |0.5 - 0.5|
    assert out["fast speed error m/s"] == pytest.approx(0.5)  # 0.5, 0, 1
    assert out["slow static share"] == pytest.approx(0.2)
    assert out["fast segmentation accuracy"] == pytest.approx(0.9)
    assert "slow pairs" in bench.summary(speed[2:], rows[2:], 1.0)
    assert "slow speed error m/s" not in bench.summary(speed[2:], rows[2:], 1.0)


def test_the_settings_share_the_weights_and_differ_in_inference(bench: ModuleType) -> None:
    torch.manual_seed(0)
    model = build_model(refined_inference(ModelConfig())).eval()
    settings = bench.settings(model)
    assert settings["manifest"] is model
    assert model.config.refine_classical_start
    assert not settings["single start"].config.refine_classical_start
    assert not settings["without doppler_refine"].config.doppler_refine
    assert inference_name(settings["plain"].config) == "plain"
    for other in settings.values():
        assert not other.training
        state = other.state_dict()
        assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())
