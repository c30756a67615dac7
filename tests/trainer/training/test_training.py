"""Training: each supervision mode lowers its loss, checkpoints resume exactly, DDP runs."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import ModelConfig, build_model
from tests.trainer.data.drives import one_log
from trainer.data import SUPERVISIONS, PairDataset, find_logs
from trainer.training import (
    CheckpointError,
    TrainConfig,
    TrainConfigError,
    load_checkpoint,
    load_model,
    train,
    validate,
)
from visc.cli import build_parser

SMALL = ModelConfig(encoder_k=(4, 8), hidden=8, feat_dim=16, cost_k=8, local_k=4)


def _config(data: Path, out: Path, mode: str = "oracle", **fields: object) -> TrainConfig:
    values: dict[str, object] = {
        "data": str(data),
        "supervision": mode,
        "out": str(out),
        "steps": 4,
        "batch_size": 4,
        "lr": 3e-3,
        "seed": 3,
        "val_fraction": 0.0,
        "max_points": 64,
        "log_every": 2,
        "device": "cpu",
    }
    values.update(fields)
    return TrainConfig.model_validate(values)


@pytest.mark.parametrize("mode", SUPERVISIONS)
def test_a_few_steps_lower_the_loss_of_each_supervision(
    sim_data: Path, tmp_path: Path, mode: str
) -> None:
    data = one_log(sim_data, tmp_path / "data")  # validation = the training log here
    config = _config(data, tmp_path / "run", mode, steps=8, val_every=8)
    torch.manual_seed(config.seed)  # the initial model of the run
    before = validate(
        build_model(SMALL),
        VISCObjective(LossConfig()),
        PairDataset.from_logs(find_logs(data), mode, 64),  # type: ignore[arg-type]
        4,
        torch.device("cpu"),
    )
    stream = io.StringIO()
    result = train(config, SMALL, stream=stream)
    lines = stream.getvalue().splitlines()
    assert result.step == 8
    assert result.history[-1][1] < before
    assert any(line.startswith("step 8/8 loss") and "pairs/s" in line for line in lines)


def test_resume_continues_exactly_as_an_unbroken_run(sim_data: Path, tmp_path: Path) -> None:
    straight = _config(sim_data, tmp_path / "a", steps=4, val_every=2, val_fraction=0.5)
    train(straight, SMALL, stream=io.StringIO())
    broken = _config(sim_data, tmp_path / "b", steps=2, val_every=2, val_fraction=0.5)
    train(broken, SMALL, stream=io.StringIO())
    resumed = train(
        broken.model_copy(update={"steps": 4, "resume": True}), SMALL, stream=io.StringIO()
    )
    assert resumed.step == 4
    a = load_file(str(tmp_path / "a" / "last.safetensors"))
    b = load_file(str(tmp_path / "b" / "last.safetensors"))
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    ma = json.loads((tmp_path / "a" / "last.json").read_text())
    mb = json.loads((tmp_path / "b" / "last.json").read_text())
    assert ma["history"] == mb["history"]
    assert ma["files"]["optimizer"]["sha256"] == mb["files"]["optimizer"]["sha256"]


def test_resume_refuses_a_changed_configuration(sim_data: Path, tmp_path: Path) -> None:
    config = _config(sim_data, tmp_path / "run", steps=2)
    train(config, SMALL, stream=io.StringIO())
    changed = config.model_copy(update={"lr": 1e-2, "resume": True, "steps": 3})
    with pytest.raises(TrainConfigError, match=r"differs in \['lr'\]"):
        train(changed, SMALL, stream=io.StringIO())
    with pytest.raises(TrainConfigError, match="no such checkpoint"):
        train(config.model_copy(update={"out": str(tmp_path / "x"), "resume": True}), SMALL)


def test_checkpoint_carries_everything_to_rebuild_and_resume(
    sim_data: Path, tmp_path: Path
) -> None:
    train(
        _config(sim_data, tmp_path / "run", steps=2, val_fraction=0.5), SMALL, stream=io.StringIO()
    )
    names = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert names == [
        "best.json",
        "best.optim.safetensors",
        "best.safetensors",
        "last.json",
        "last.optim.safetensors",
        "last.safetensors",
    ]
    ckpt = load_checkpoint(tmp_path / "run", "last")
    m = ckpt.manifest
    assert m["step"] == 2
    assert m["code_version"]
    assert ModelConfig.from_dict(m["model_config"]) == SMALL
    assert LossConfig.from_dict(m["loss_config"]) == LossConfig()
    assert TrainConfig.model_validate(m["train_config"]).supervision == "oracle"
    assert m["optimizer"]["param_groups"][0]["lr"] == pytest.approx(3e-3)
    assert set(m["data"]["train"]["logs"]).isdisjoint(m["data"]["val"]["logs"])
    first = next(iter(ckpt.optimizer["state"].values()))
    assert {"exp_avg", "exp_avg_sq", "step"} <= set(first)
    model, _ = load_model(tmp_path / "run")
    assert model.config == SMALL


def test_a_torn_checkpoint_is_refused(sim_data: Path, tmp_path: Path) -> None:
    train(_config(sim_data, tmp_path / "run", steps=1), SMALL, stream=io.StringIO())
    weights = tmp_path / "run" / "best.safetensors"
    weights.write_bytes(weights.read_bytes()[:-8])
    with pytest.raises(CheckpointError, match="sha256"):
        load_model(tmp_path / "run")


def test_validation_needs_two_logs_or_no_held_out_share(tmp_path: Path, sim_data: Path) -> None:
    one = tmp_path / "one"
    first = find_logs(sim_data)[0]
    (one / first.vehicle).mkdir(parents=True)
    for p in first.mcap.parent.glob(f"{first.log}.*"):
        (one / first.vehicle / p.name).write_bytes(p.read_bytes())
    with pytest.raises(TrainConfigError, match="cannot be split by log"):
        train(_config(one, tmp_path / "run", val_fraction=0.2), SMALL)


def test_visc_train_flow_is_a_registered_subcommand() -> None:
    args = build_parser().parse_args(
        ["train", "flow", "--data", "d", "--supervision", "self", "--out", "o", "--steps", "3"]
    )
    assert args.steps == 3
    assert args.func.__module__ == "trainer.commands.train_flow"
    args = build_parser().parse_args(["eval", "flow", "--model", "m", "--data", "d"])
    assert args.func.__module__ == "trainer.commands.eval_flow"


def test_ddp_with_two_gloo_processes_runs_two_steps(sim_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
    cmd += ["-m", "visc", "train", "flow", "--data", str(sim_data), "--supervision"]
    cmd += ["self", "--out", str(out), "--steps", "2", "--batch-size", "2", "--max-points"]
    cmd += ["64", "--device", "cpu", "--val-fraction", "0.5", "--log-every", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "2 process(es)" in done.stdout
    assert done.stdout.count("step 2/2 loss") == 1  # rank 0 alone reports
    manifest = json.loads((out / "last.json").read_text())
    assert manifest["step"] == 2
    assert manifest["data"]["world"] == 2
