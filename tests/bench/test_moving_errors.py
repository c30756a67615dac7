"""``bench/moving_errors.py`` splits the truly moving points' errors by what each source called
them, along and across the line of sight, and by the origin of their label."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest
import torch

from radarflow.model import ModelConfig, build_model
from tests.bench.modules import bench_module
from trainer.evaluation import EvalPair


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("moving_errors")


def test_an_error_splits_into_its_radial_and_tangential_parts(bench: ModuleType) -> None:
    err = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    xyz = np.array([[10.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    radial, tangential = bench.split_los(err, xyz)
    assert radial == pytest.approx([3.0, 0.0])
    assert tangential == pytest.approx([4.0, 2.0])


def test_a_label_origin_is_optical_radar_or_static(bench: ModuleType) -> None:
    arrays = {
        "dynamic_flow_valid": np.array([True, True, False, False]),
        "optical_flow_valid": np.array([True, False, True, False]),
    }
    assert bench.origins(arrays).tolist() == [0, 1, 2, 2]


def test_rows_split_by_range_call_and_origin(bench: ModuleType) -> None:
    mv = bench.Moving(
        err=np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 0.5]]),
        xyz=np.array([[5.0, 0.0, 0.0], [30.0, 0.0, 0.0], [40.0, 0.0, 0.0]]),
        static=np.array([True, False, False]),
        origin=np.array([2, 1, -1], np.int8),
    )
    every, near, far = bench.rows("m", mv, 20.0)
    assert (every.ranges, near.ranges, far.ranges) == ("all", "0-20 m", "20+ m")
    assert [every.points, near.points, far.points] == [3, 1, 2]
    assert every.epe_m == pytest.approx(1.5)
    assert every.static_share == pytest.approx(1 / 3)
    assert every.epe_called_static_m == pytest.approx(1.0)
    assert every.epe_called_dynamic_m == pytest.approx(1.75)
    assert every.radial_m == pytest.approx(1 / 3)
    assert every.tangential_m == pytest.approx(3.5 / 3)
    assert every.epe_by_origin_m["static"] == pytest.approx(1.0)
    assert every.epe_by_origin_m["radar"] == pytest.approx(3.0)
    assert math.isnan(every.epe_by_origin_m["optical"])
    assert far.origin_share == pytest.approx({"optical": 0.0, "radar": 0.5, "static": 0.0})
    assert math.isnan(near.epe_called_dynamic_m)
    line = bench.markdown([near]).splitlines()[-1]
    assert line == (
        "| m | 0-20 m | 1 | 1.000 | 100.0 | 1.000 | nan | 1.000 | 0.000 "
        "| nan (0) / nan (0) / 1.000 (100) |"
    )


def test_a_model_is_scored_on_the_moving_points_with_their_joined_label_origin(
    bench: ModuleType,
) -> None:
    rng = np.random.default_rng(0)
    config = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)
    torch.manual_seed(0)
    model = build_model(config).eval()

    def pair(index: int, moving: list[bool]) -> EvalPair:
        pc1 = rng.normal(size=(len(moving), 5)).astype(np.float32) * 5
        return EvalPair(
            "log", index, pc1, pc1.copy(), 0.1, np.zeros((len(moving), 3), np.float32),
            np.eye(4), np.array(moving),
        )  # fmt: skip

    known, unknown = pair(0, [True, False, True, False, False, False]), pair(1, [True] * 6)
    keyed = {known.pc1.tobytes(): np.array([0, 2, 1, 2, 2, 2], np.int8)}
    mv = bench.model_moving(model, [known, unknown], keyed)
    assert [mv.err.shape, mv.xyz.shape, mv.static.shape] == [(8, 3), (8, 3), (8,)]
    assert mv.origin.tolist() == [0, 1, -1, -1, -1, -1, -1, -1]
    assert np.allclose(mv.xyz[:2], known.pc1[[0, 2], :3])
