"""The lr drop's fixed phase (``drop_steps``) and its own L_dyn targets (``drop_dyn_labels``)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import torch

from radarflow.data import DynLabels, with_dyn_labels
from radarflow.losses import LossConfig, VISCObjective
from shared.errors import ConfigError
from tests.trainer.training.runs import SMALL, tiny_command, tiny_config
from trainer.data import PairDataset, find_logs, split_by_log
from trainer.training import load_checkpoint, load_model, train, validate
from trainer.training.errors import TrainConfigError


def _val_set(sim_data: Path, labels: DynLabels) -> PairDataset:
    config = tiny_config(sim_data, sim_data, max_points=512)
    _, val_logs = split_by_log(find_logs(sim_data), config.val_fraction, config.seed)
    base = PairDataset.from_logs(val_logs, "visc", config.max_points)
    return PairDataset([with_dyn_labels(s, labels) for s in base.samples], base.max_points)


def test_the_drop_phase_is_its_fixed_budget_with_its_own_best(
    sim_data: Path, tmp_path: Path
) -> None:
    plain = train(tiny_config(sim_data, tmp_path / "plain"), SMALL, stream=io.StringIO())
    stream = io.StringIO()
    config = tiny_config(sim_data, tmp_path / "drop", lr_drop=0.25, drop_steps=4)
    dropped = train(config, SMALL, stream=stream)
    assert dropped.history[: len(plain.history)] == plain.history
    assert dropped.step == plain.step + 4
    assert dropped.stop_reason == "the 4 steps after the lr drop are done"
    after = dropped.history[len(plain.history) :]
    assert [s for s, _ in after] == [plain.step + k for k in (1, 2, 3, 4)]
    # best is the phase's own lowest validation, even above the first phase's best.
    best = load_checkpoint(tmp_path / "drop", "best")
    low = min(after, key=lambda h: h[1])
    assert (best.step, best.manifest["val_loss"]) == (low[0], pytest.approx(low[1]))
    assert dropped.best_val == pytest.approx(low[1])
    assert f"best validation loss {low[1]:.4f} at step {low[0]}" in stream.getvalue()
    assert "then once from best at lr x 0.25, 4 steps, L_dyn on all labels" in stream.getvalue()


def test_the_cap_also_makes_the_drop_and_leaves_its_budget(sim_data: Path, tmp_path: Path) -> None:
    capped = tiny_config(sim_data, tmp_path / "run", lr_drop=0.25, drop_steps=3, max_steps=2)
    result = train(capped, SMALL, stream=io.StringIO())
    assert result.step == 5
    last = load_checkpoint(tmp_path / "run", "last")
    assert last.manifest["lr_drop"]["at_step"] == 2
    assert last.manifest["train_config"]["drop_steps"] == 3


def test_after_the_drop_l_dyn_takes_the_drop_labels(sim_data: Path, tmp_path: Path) -> None:
    runs = {
        d: train(
            tiny_config(
                sim_data,
                tmp_path / d,
                lr_drop=0.25,
                drop_steps=2,
                drop_dyn_labels=d,
                max_steps=3,
                max_points=512,  # the first 64 points of each cloud carry no dynamic flow here
            ),
            SMALL,
            stream=io.StringIO(),
        )
        for d in ("all", "tracked")
    }
    at = load_checkpoint(tmp_path / "all", "last").manifest["lr_drop"]["at_step"]
    before = [h for h in runs["all"].history if h[0] <= at]
    assert before == [h for h in runs["tracked"].history if h[0] <= at]
    assert runs["all"].history[len(before) :] != runs["tracked"].history[len(before) :]
    # The last validation is the objective on the tracked labels of the validation logs.
    model, last = load_model(tmp_path / "tracked", "last")
    val = validate(
        model, VISCObjective(LossConfig()), _val_set(sim_data, "tracked"), 4, torch.device("cpu")
    )
    assert last.manifest["val_loss"] == pytest.approx(val, rel=1e-6)
    assert last.manifest["train_config"]["drop_dyn_labels"] == "tracked"


def test_a_run_resumed_in_the_drop_phase_goes_on_as_an_unbroken_one(
    sim_data: Path, tmp_path: Path
) -> None:
    fields = {"lr_drop": 0.25, "drop_dyn_labels": "tracked", "max_steps": 3}
    straight = train(
        tiny_config(sim_data, tmp_path / "a", drop_steps=4, **fields), SMALL, stream=io.StringIO()
    )
    broken = tiny_config(sim_data, tmp_path / "b", drop_steps=1, **fields)
    train(broken, SMALL, stream=io.StringIO())
    again = broken.model_copy(update={"drop_steps": 4, "resume": True})
    resumed = train(again, SMALL, stream=io.StringIO())
    assert resumed.history == straight.history
    assert resumed.best_val == straight.best_val
    a, b = load_checkpoint(tmp_path / "a", "last"), load_checkpoint(tmp_path / "b", "last")
    assert all(torch.equal(a.weights[k], b.weights[k]) for k in a.weights)
    assert (
        load_checkpoint(tmp_path / "a", "best").step == load_checkpoint(tmp_path / "b", "best").step
    )


def test_the_drop_fields_need_the_drop(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="drop_steps needs lr_drop"):
        tiny_config(tmp_path, tmp_path / "run", drop_steps=3)
    with pytest.raises(ValueError, match="drop_dyn_labels needs drop_steps"):
        tiny_config(tmp_path, tmp_path / "run", lr_drop=0.5, drop_dyn_labels="tracked")


def test_the_command_takes_the_drop_phase(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    drop = ["--lr-drop", "0.5", "--drop-steps", "2", "--drop-dyn-labels", "tracked"]
    manifest = tiny_command(sim_data, tmp_path / "run", "visc", *drop)
    assert manifest["step"] == 4
    assert isinstance(manifest["train_config"], dict)
    assert manifest["train_config"]["drop_steps"] == 2
    assert manifest["train_config"]["drop_dyn_labels"] == "tracked"
    assert "the 2 steps after the lr drop are done" in capsys.readouterr().out


def test_the_command_drops_by_default_under_early_stopping(sim_data: Path, tmp_path: Path) -> None:
    visc = tiny_command(sim_data, tmp_path / "visc", "visc", "--drop-steps", "1")
    got = visc["train_config"]
    assert isinstance(got, dict)
    assert (got["lr_drop"], got["drop_steps"], got["drop_dyn_labels"]) == (0.1, 1, "tracked")
    assert visc["step"] == 3
    # The oracle's camera-seen dynamic labels are the truth: its drop phase keeps them.
    oracle = tiny_command(sim_data, tmp_path / "oracle", "oracle", "--drop-steps", "1")
    assert isinstance(oracle["train_config"], dict)
    assert oracle["train_config"]["drop_dyn_labels"] == "all"


def test_no_lr_drop_writes_the_manifest_of_before(sim_data: Path, tmp_path: Path) -> None:
    plain = tiny_command(sim_data, tmp_path / "plain", "visc", "--no-lr-drop")
    fixed = tiny_command(sim_data, tmp_path / "fixed", "visc", "--steps", "2")
    for manifest in (plain, fixed):
        assert isinstance(manifest["train_config"], dict)
        assert not {"lr_drop", "drop_steps", "drop_dyn_labels"} & set(manifest["train_config"])
        assert "lr_drop" not in manifest
    both = ["--no-lr-drop", "--lr-drop", "0.5"]
    with pytest.raises(ConfigError, match="--no-lr-drop beside"):
        tiny_command(sim_data, tmp_path / "both", "visc", *both)


def test_a_run_of_before_resumes_with_no_lr_drop_only(sim_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    before = tiny_command(sim_data, run, "visc", "--no-lr-drop")
    assert before["step"] == 2
    with pytest.raises(TrainConfigError, match=r"differs in \['drop_dyn_labels', 'lr_drop'\]"):
        tiny_command(sim_data, run, "visc", "--resume", "--max-steps", "3")
    more = ["--resume", "--no-lr-drop", "--max-steps", "3", "--patience", "5"]
    again = tiny_command(sim_data, run, "visc", *more)
    assert again["step"] == 3
