"""Scores on real-format pairs: known flow gives known figures, from shared.metrics."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shared.metrics import flow_metrics
from tests.trainer.realradar.scenes import tiny_run, write_pairs
from trainer.evaluation import Prediction
from trainer.realradar import (
    RealPair,
    SelfLossMeter,
    evaluate_real,
    label_check,
    motion_subsets,
    read_pairs,
    real_baseline_predictor,
    real_model_predictor,
)
from trainer.training import load_model
from visc.cli import main


def _truth(pair: RealPair) -> Prediction:
    assert pair.flow is not None
    assert pair.static is not None
    return Prediction(pair.flow, pair.T_21, ~pair.static)


def test_the_true_answer_scores_perfectly_and_the_proxy_counts_the_movers(
    tmp_path: Path,
) -> None:
    pairs = read_pairs(write_pairs(tmp_path, range(3), truth=True))
    m = evaluate_real(_truth, pairs).metrics
    assert m.truth_pairs == 3
    assert m.pairs == 3
    assert m.points == 3 * 48
    assert m.epe_m == pytest.approx(0.0, abs=1e-6)
    assert m.acc_s == 1.0
    assert m.acc_r == 1.0
    assert m.miou == 1.0
    assert m.iou_static == 1.0
    assert m.iou_dynamic == 1.0
    assert m.rte_m == pytest.approx(0.0, abs=1e-9)
    assert m.rae_deg == pytest.approx(0.0, abs=1e-6)
    # The proxy treats the 6 movers (1 m sideways each) of 48 points as static.
    assert m.proxy_epe_m == pytest.approx(6 / 48, abs=1e-5)
    assert m.proxy_acc_s == pytest.approx(42 / 48)
    assert m.dynamic_share == pytest.approx(6 / 48)


def test_a_constant_flow_error_shows_in_epe_per_pair_and_pooled(tmp_path: Path) -> None:
    pairs = read_pairs(write_pairs(tmp_path, range(2), truth=True))

    def off(pair: RealPair) -> Prediction:
        p = _truth(pair)
        return Prediction(p.flow + np.array([0.0, 0.0, 0.2]), p.T_21, p.dynamic)

    ev = evaluate_real(off, pairs)
    assert ev.metrics.epe_m == pytest.approx(0.2, abs=1e-5)
    assert [s.epe_m for s in ev.per_pair] == pytest.approx([0.2, 0.2], abs=1e-5)
    expected = flow_metrics(pairs[0].flow + np.array([0.0, 0.0, 0.2]), pairs[0].rigid_flow)
    assert ev.per_pair[0].proxy_epe_m == pytest.approx(expected.epe_m)


def test_pairs_without_truth_get_no_truth_figures(tmp_path: Path) -> None:
    pairs = read_pairs(write_pairs(tmp_path, range(2)))
    ev = evaluate_real(real_baseline_predictor(), pairs)
    assert ev.metrics.truth_pairs == 0
    assert ev.metrics.epe_m is None
    assert ev.metrics.miou is None
    assert ev.per_pair[0].epe_m is None
    assert np.isfinite([ev.metrics.rte_m, ev.metrics.l_self, ev.metrics.proxy_epe_m]).all()


def test_l_self_is_lower_for_the_true_flow_than_for_no_flow(tmp_path: Path) -> None:
    pair = read_pairs(write_pairs(tmp_path, range(1), truth=True))[0]
    meter = SelfLossMeter()
    assert meter(pair, pair.flow) < meter(pair, np.zeros_like(pair.flow))  # type: ignore[arg-type]


def test_the_label_check_finds_trans_consistent_with_doppler(tmp_path: Path) -> None:
    check = label_check(read_pairs(write_pairs(tmp_path, range(2))))
    assert check["pairs"] == 2
    assert check["identity_trans_pairs"] == 0
    assert check["trans_vr_residual_median_mps"] < 1e-3  # static points: exact v_r
    assert check["align_trans_m2"] < check["align_identity_m2"]
    assert check["align_trans_m2"] < check["align_trans_transposed_m2"]


def test_the_model_predictor_answers_every_point(tmp_path: Path) -> None:
    pairs = read_pairs(write_pairs(tmp_path / "d", range(1)))
    model, _ = load_model(tiny_run(tmp_path / "run"))
    pred = real_model_predictor(model)(pairs[0])
    assert pred.flow.shape == (48, 3)
    assert pred.T_21.shape == (4, 4)
    assert pred.dynamic.shape == (48,)


def test_eval_real_command_reports_model_and_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_pairs(tmp_path / "held_out", range(2), truth=True)
    run = tiny_run(tmp_path / "run")
    argv = ["eval", "real", "--model", str(run), "--data", str(data), "--json", "--per-pair"]
    assert main([*argv, "--out", str(tmp_path / "report")]) == 0
    body = json.loads(capsys.readouterr().out)
    assert body["order"] == ["model", "classical (Doppler + rigid)"]
    for name in body["order"]:
        m = body["methods"][name]
        assert m["truth_pairs"] == 2
        assert m["epe_m"] is not None
        assert len(m["per_pair"]) == 2
    assert body["label_check"]["pairs"] == 2
    assert set(body["methods"]["model"]["subsets"]) == {"moving"}
    assert (tmp_path / "report" / "eval_real.json").is_file()
    assert main(["eval", "real", "--model", str(run), "--data", str(tmp_path / "none")]) == 4


def test_eval_real_compare_scores_models_side_by_side_with_the_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_pairs(tmp_path / "d", range(2))
    a, b = tiny_run(tmp_path / "a", seed=0), tiny_run(tmp_path / "b", seed=1)
    argv = ["eval", "real", "--data", str(data), "--json", "--compare", f"A={a}", f"B={b}"]
    assert main(argv) == 0
    body = json.loads(capsys.readouterr().out)
    assert body["order"] == ["A", "B", "classical (Doppler + rigid)"]
    assert set(body["models"]) == {"A", "B"}
    assert body["methods"]["A"]["proxy_epe_m"] != body["methods"]["B"]["proxy_epe_m"]
    assert main([*argv[:-2], f"A={a}", f"A={b}"]) == 2
    assert main([*argv[:-2], "nameless"]) == 2


def test_motion_subsets_follow_the_speed_of_trans(tmp_path: Path) -> None:
    pairs = read_pairs(write_pairs(tmp_path, range(2)))  # 10 m/s
    still = replace(pairs[1], T_12=np.eye(4))
    assert motion_subsets([pairs[0], still]) == {"moving": [0], "still": [1]}
