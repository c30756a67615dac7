"""``bench/arterial_breakdown.py`` averages flow errors per range bin and truth class, and shows
each bin's share of the points."""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch

from radarflow.model import ModelConfig, build_model, refined_inference
from tests.bench.modules import bench_module
from trainer.training.checkpoint import save_checkpoint


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("arterial_breakdown")


def test_bins_are_named_with_the_last_open(bench: ModuleType) -> None:
    assert bench.bin_names((0.0, 20.0, 40.0)) == ["0-20 m", "20-40 m", "40+ m"]


def test_each_cell_averages_its_bin_and_class(bench: ModuleType) -> None:
    err = np.array([1.0, 3.0, 10.0, 0.5, 0.7])
    rng = np.array([5.0, 15.0, 25.0, 30.0, 99.0])
    moving = np.array([False, True, True, False, False])
    cells = {(c.bin, c.motion): c for c in bench.binned("m", err, rng, moving, (0.0, 20.0, 40.0))}
    assert cells[("0-20 m", "all")].epe_m == pytest.approx(2.0)
    assert cells[("0-20 m", "static")].epe_m == pytest.approx(1.0)
    assert cells[("0-20 m", "moving")].epe_m == pytest.approx(3.0)
    assert cells[("20-40 m", "moving")].points == 1
    assert cells[("20-40 m", "all")].share == pytest.approx(0.4)
    assert cells[("40+ m", "static")].epe_m == pytest.approx(0.7)
    empty = cells[("40+ m", "moving")]
    assert empty.points == 0
    assert math.isnan(empty.epe_m)


def test_markdown_has_a_row_per_source_and_class(bench: ModuleType) -> None:
    err, rng = np.array([1.0, 2.0]), np.array([10.0, 50.0])
    moving = np.array([True, False])
    cells = bench.binned("a", err, rng, moving, (0.0, 20.0)) + bench.binned(
        "b", err, rng, moving, (0.0, 20.0)
    )
    rows = bench.markdown(cells, (0.0, 20.0)).splitlines()
    assert len(rows) == 2 + 2 * 3
    assert rows[2] == "| a | all | 1.000 (50.0 %) | 2.000 (50.0 %) |"
    assert rows[4] == "| a | moving | 1.000 (50.0 %) | nan (0.0 %) |"


def test_a_run_scored_refined_keeps_its_weights_under_the_refined_setting(
    bench: ModuleType, tmp_path: Path
) -> None:
    config = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)
    torch.manual_seed(0)
    model = build_model(config)
    manifest = {"model_config": config.to_dict(), "train_config": {}, "step": 7}
    save_checkpoint(tmp_path, "best", model, torch.optim.Adam(model.parameters()), manifest)
    plain, step = bench.model_under(tmp_path, "manifest")
    refined, _ = bench.model_under(tmp_path, "refined")
    assert step == 7
    assert plain.config == config
    assert refined.config == refined_inference(config)
    for name, value in model.state_dict().items():
        assert torch.equal(refined.state_dict()[name], value)
    assert not refined.training


def test_a_summary_row_prints_the_pooled_figures_in_table_order(bench: ModuleType) -> None:
    m = {"epe_m": 0.05, "epe_static_m": 0.02, "epe_dynamic_m": 0.2, "rte_m": 0.01}
    m |= {"rae_deg": 0.03, "miou": 0.8}
    row = bench.summary_row("oracle (refined)", 1125, m)
    assert (
        row == "| oracle (refined) | 1125 | 0.0500 | 0.0200 | 0.2000 | 0.0100 | 0.0300 | 0.8000 |"
    )
    assert bench.summary_row("classical", None, m).startswith("| classical |  | 0.0500 |")
    assert row.count("|") == bench.SUMMARY_HEAD.splitlines()[0].count("|")
