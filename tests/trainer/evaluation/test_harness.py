"""The evaluation harness scores with shared.metrics; the classical baseline finds ego-motion."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from shared.geometry import se3, se3_inv, so3_exp, static_flow
from shared.metrics import flow_metrics, miou, transform_metrics
from tests.trainer.data.drives import one_log
from trainer.data import find_logs
from trainer.evaluation import (
    DopplerConfig,
    EvalMetrics,
    Prediction,
    classical_flow,
    doppler_velocity,
    eval_pairs,
    evaluate,
    markdown,
    score,
)
from trainer.evaluation.figure import PANEL, busiest, flow_figure
from visc.cli import main


def _static_scene(
    rng: np.random.Generator, v: np.ndarray, n: int = 200, movers: int = 0, noise: float = 0.02
) -> np.ndarray:
    """A radar cloud (N, 5) of static points seen from a radar moving at ``v`` (its frame)."""
    xyz = np.column_stack([rng.uniform(2, 40, n), rng.uniform(-15, 15, n), rng.uniform(-1.5, 3, n)])
    d = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    vr = -d @ v + rng.normal(0, noise, n)
    vr[:movers] += rng.uniform(2, 6, movers) * rng.choice([-1, 1], movers)
    return np.column_stack([xyz, vr, rng.normal(0, 5, n)]).astype(np.float32)


@pytest.mark.parametrize("v", [(8.0, 0.0, 0.0), (3.0, -1.0, 0.2), (0.0, 0.0, 0.0)])
def test_baseline_recovers_the_ego_velocity_of_a_static_scene(v: tuple[float, ...]) -> None:
    rng = np.random.default_rng(1)
    cloud = _static_scene(rng, np.array(v), movers=40)
    ego = doppler_velocity(cloud, DopplerConfig())
    np.testing.assert_allclose(ego.velocity, v, atol=0.05)
    assert not ego.inliers[:40].any()  # the moving points are the outliers
    assert ego.inliers[40:].mean() > 0.95


def test_baseline_flow_is_the_rigid_flow_of_the_ego_motion() -> None:
    rng = np.random.default_rng(2)
    v, dt, yaw = np.array([10.0, 0.0, 0.0]), 0.1, np.radians(1.5)
    pc1 = _static_scene(rng, v, noise=0.0)
    R_12 = so3_exp(np.array([0.0, 0.0, yaw]))
    T_21 = se3_inv(se3(R_12, v * dt))
    xyz2 = pc1[:, :3] @ T_21[:3, :3].T + T_21[:3, 3]
    pc2 = np.column_stack([xyz2, pc1[:, 3:]]).astype(np.float32)
    pred = classical_flow(pc1, pc2, dt)
    truth = static_flow(T_21, pc1[:, :3].astype(np.float64))
    assert flow_metrics(pred.flow, truth).epe_m < 0.05
    assert transform_metrics(T_21, pred.T_21).rae_deg < 0.06
    no_yaw = classical_flow(pc1, pc2, dt, DopplerConfig(yaw_search_deg=0.0))
    assert flow_metrics(no_yaw.flow, truth).epe_m > 0.2  # the yaw search is what fixes this


def test_harness_metrics_equal_shared_metrics_on_the_same_arrays(sim_data: Path) -> None:
    pairs = eval_pairs(find_logs(sim_data)[:1])
    rng = np.random.default_rng(0)
    preds = []
    for p in pairs:
        flip = rng.random(len(p.pc1)) < 0.1
        noise = se3(so3_exp(rng.normal(0, 0.003, 3)), rng.normal(0, 0.05, 3))
        preds.append(
            Prediction(p.flow + rng.normal(0, 0.05, p.flow.shape), p.T_21 @ noise, p.dynamic ^ flip)
        )
    got = evaluate(lambda pair: preds[pairs.index(pair)], pairs)
    flow = flow_metrics(
        np.concatenate([q.flow for q in preds]), np.concatenate([p.flow for p in pairs])
    )
    poses = transform_metrics(np.stack([p.T_21 for p in pairs]), np.stack([q.T_21 for q in preds]))
    seg = miou(
        np.concatenate([q.dynamic for q in preds]), np.concatenate([p.dynamic for p in pairs])
    )
    assert got.epe_m == flow.epe_m
    assert got.acc_s == flow.acc_s
    assert got.acc_r == flow.acc_r
    assert got.rte_m == poses.rte_m
    assert got.rae_deg == poses.rae_deg
    assert got.miou == seg
    assert got.points == sum(len(p.pc1) for p in pairs)
    moving = np.concatenate([p.dynamic for p in pairs])
    err = np.linalg.norm(
        np.concatenate([q.flow for q in preds]) - np.concatenate([p.flow for p in pairs]), axis=1
    )
    assert got.epe_dynamic_m == pytest.approx(err[moving].mean())
    assert got.epe_static_m == pytest.approx(err[~moving].mean())


def test_the_truth_scores_perfectly(sim_data: Path) -> None:
    pairs = eval_pairs(find_logs(sim_data)[:1])
    m = score([Prediction(p.flow, p.T_21, p.dynamic) for p in pairs], pairs)
    assert m.epe_m == 0.0
    assert m.acc_s == 1.0
    assert m.rte_m == pytest.approx(0.0, abs=1e-9)
    assert m.miou == 1.0


def test_eval_pairs_carry_the_truth_transform_between_frames(sim_data: Path) -> None:
    pairs = eval_pairs(find_logs(sim_data)[:1])
    assert [p.index for p in pairs] == list(range(len(pairs)))
    still = pairs[0]  # the car stands still at the start: static flow is (almost) zero
    assert np.abs(still.T_21[:3, 3]).max() < 1e-6
    np.testing.assert_allclose(
        still.flow[~still.dynamic],
        static_flow(still.T_21, still.pc1[~still.dynamic, :3]),
        atol=1e-4,
    )


def test_markdown_table_has_one_row_per_method() -> None:
    m = EvalMetrics(0.1, 0.5, 0.7, 0.05, 0.2, 0.8, 10, 1000, epe_static_m=0.04, epe_dynamic_m=0.6)
    text = markdown([("a", m), ("b", m)])
    assert "| a | 0.100 | 0.040 | 0.600 | 0.500 | 0.700 | 0.050 | 0.200 | 0.800 | 10 |" in text
    assert text.count("\n| ") == 4  # header, rule, two rows


def _one_step_run(data: Path, run: Path) -> Path:
    """A ``self``-supervised run of one optimiser step (``visc train flow``) in ``run``."""
    argv = ["train", "flow", "--data", str(data), "--supervision", "self", "--out", str(run)]
    argv += ["--steps", "1", "--max-points", "64", "--val-fraction", "0.5", "--device", "cpu"]
    assert main(argv) == 0
    return run


def test_eval_command_compares_models_with_the_classical_baseline(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _one_step_run(sim_data, tmp_path / "run")
    capsys.readouterr()
    held_out = one_log(sim_data, tmp_path / "held-out")
    out = tmp_path / "report"
    argv = ["eval", "flow", "--compare", f"self={run / 'best.json'}"]
    argv += ["--data", str(held_out), "--out", str(out)]
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "classical (Doppler + rigid)" in table
    assert "EPE m" in table
    report = json.loads((out / "eval.json").read_text())
    assert report["order"] == ["self", "classical (Doppler + rigid)"]
    assert report["models"]["self"]["supervision"] == "self"
    assert (out / "eval.md").read_text().count("\n| ") == 4
    assert main(["eval", "flow", "--model", str(run), "--data", str(held_out), "--json"]) == 0
    single = json.loads(capsys.readouterr().out)
    assert {"epe_m", "acc_s", "acc_r", "rte_m", "rae_deg", "miou"} <= set(single)
    assert single == report["methods"]["self"]


def test_eval_command_draws_the_figure_of_the_busiest_pair(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _one_step_run(sim_data, tmp_path / "run")
    png = tmp_path / "fig" / "flow.png"
    argv = ["eval", "flow", "--model", str(run), "--data", str(sim_data), "--figure", str(png)]
    assert main(argv) == 0
    picture = cv2.imread(str(png))
    assert picture is not None
    assert picture.shape[1] == 2 * PANEL + 6
    assert main([*argv, "--pair", "100000"]) == 2
    capsys.readouterr()


def test_busiest_pair_is_the_one_with_the_most_moving_points(
    sim_data: Path, tmp_path: Path
) -> None:
    pairs = eval_pairs(find_logs(sim_data)[:1])
    k = busiest(pairs)
    assert pairs[k].dynamic.sum() == max(p.dynamic.sum() for p in pairs)
    truth = Prediction(pairs[k].flow, pairs[k].T_21, pairs[k].dynamic)
    assert flow_figure(pairs[k], truth, tmp_path / "t.png").is_file()


def test_eval_command_refuses_a_bad_compare_item(
    sim_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", "flow", "--compare", "nameless", "--data", str(sim_data)]) == 2
    assert "NAME=MODEL" in capsys.readouterr().err
