"""The inference setting of ``visc train flow``: carried by the manifest, kept on resume, scored
under it by validation and ``visc eval flow`` (and under another one on request)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import ModelConfig, build_model, inference_name, refined_inference
from trainer.data import PairDataset, find_logs
from trainer.training import (
    INFERENCE,
    TrainConfig,
    TrainConfigError,
    load_checkpoint,
    load_model,
    model_config_for,
    train,
    validate,
)
from visc.cli import main

# The legacy manifest keys of ModelConfig(): what every run wrote before the added fields.
LEGACY_KEYS = {
    "schema_version", "xyz_scale", "vr_scale", "rcs_offset", "rcs_scale", "encoder_k",
    "encoder_radius", "hidden", "feat_dim", "cost_k", "local_k", "static_threshold",
    "weight_floor",
}  # fmt: skip


def _config(data: Path, out: Path, **fields: object) -> TrainConfig:
    values: dict[str, object] = {
        "data": str(data), "supervision": "oracle", "out": str(out), "steps": 2,
        "batch_size": 4, "seed": 3, "val_fraction": 0.5, "max_points": 64, "device": "cpu",
    }  # fmt: skip
    values.update(fields)
    return TrainConfig.model_validate(values)


def _flow_cli(data: Path, run: Path, *extra: str) -> None:
    argv = ["train", "flow", "--data", str(data), "--supervision", "oracle", "--out", str(run)]
    argv += ["--steps", "2", "--batch-size", "4", "--max-points", "64", "--val-fraction", "0.5"]
    assert main([*argv, "--seed", "3", "--device", "cpu", *extra]) == 0


def test_a_new_run_carries_the_default_inference_in_its_manifest(
    sim_data: Path, tmp_path: Path
) -> None:
    assert INFERENCE == "refined"
    train(_config(sim_data, tmp_path / "run"), stream=io.StringIO())
    manifest = json.loads((tmp_path / "run" / "best.json").read_text())
    assert manifest["model_config"]["rigid_prior"] == "checked-radial"
    assert manifest["model_config"]["doppler_refine"] is True
    assert manifest["model_config"]["prior_in_training"] is False
    model, _ = load_model(tmp_path / "run")
    assert model.config == refined_inference(ModelConfig()) == model_config_for()


def test_plain_writes_the_legacy_manifest_and_refined_trains_the_same_weights(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _flow_cli(sim_data, tmp_path / "plain", "--inference", "plain")
    _flow_cli(sim_data, tmp_path / "refined", "--inference", "refined")
    plain = json.loads((tmp_path / "plain" / "last.json").read_text())
    refined = json.loads((tmp_path / "refined" / "last.json").read_text())
    assert set(plain["model_config"]) == LEGACY_KEYS  # an old reader reads it as before
    assert inference_name(load_model(tmp_path / "plain")[0].config) == "plain"
    assert set(refined["model_config"]) - LEGACY_KEYS == {
        "rigid_prior", "doppler_refine", "prior_in_training", "doppler_segments"
    }  # fmt: skip
    # Training steps are the plain network's under either setting: the same weights...
    a = load_file(str(tmp_path / "plain" / "last.safetensors"))
    b = load_file(str(tmp_path / "refined" / "last.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    # ...and validation (eval mode) scores each under its own setting.
    assert plain["history"][-1][1] != refined["history"][-1][1]
    out = capsys.readouterr().out
    assert "(plain inference)" in out
    assert "(refined inference)" in out


def test_validation_scores_the_same_weights_differently_under_each_setting(
    sim_data: Path,
) -> None:
    torch.manual_seed(0)
    plain = build_model(ModelConfig())
    refined = build_model(refined_inference(ModelConfig()))
    refined.load_state_dict(plain.state_dict())
    data = PairDataset.from_logs(find_logs(sim_data), "oracle", 64)
    objective = VISCObjective(LossConfig())
    losses = [validate(m, objective, data, 4, torch.device("cpu")) for m in (plain, refined)]
    assert losses[0] != losses[1]
    assert refined.training  # validate puts the model back in training mode


def test_resume_keeps_the_runs_own_inference_whatever_the_default(
    sim_data: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    _flow_cli(sim_data, run, "--inference", "plain")
    resumed = _config(sim_data, run, steps=3, resume=True)
    assert train(resumed, stream=io.StringIO()).step == 3  # model_config None: the run's own
    assert load_checkpoint(run, "last").model_config == ModelConfig()
    with pytest.raises(TrainConfigError, match=r"differs in \['model_config'\]"):
        train(resumed.model_copy(update={"steps": 4}), model_config_for("refined"))


def test_eval_flow_scores_a_plain_run_under_refined_as_the_refined_run(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _flow_cli(sim_data, tmp_path / "plain", "--inference", "plain")
    _flow_cli(sim_data, tmp_path / "refined", "--inference", "refined")
    # The same weights (test above); take the last checkpoints, best may differ by validation.
    capsys.readouterr()

    def score(run: str, *extra: str) -> dict[str, float]:
        where = str(tmp_path / run / "last.json")
        argv = ["eval", "flow", "--model", where, "--data", str(sim_data), "--json", *extra]
        assert main(argv) == 0
        result: dict[str, float] = json.loads(capsys.readouterr().out)
        return result

    as_trained = score("refined")
    assert score("plain", "--inference", "refined") == as_trained
    assert score("refined", "--inference", "plain") == score("plain")
    assert score("plain") != as_trained
