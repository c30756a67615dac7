"""Early stopping: the rule on histories, and the loop that follows it on a tiny drive."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from shared.errors import ConfigError
from tests.trainer.training.runs import SMALL, tiny_config
from trainer.training import TrainConfig, load_checkpoint, train
from trainer.training.stopping import EarlyStopping
from visc.cli import build_parser

RULE = EarlyStopping(patience=2, min_delta=0.01, min_steps=0, max_steps=100)


def _config(data: Path, out: Path, **fields: object) -> TrainConfig:
    """This file's tiny run: oracle labels, patience 2, up to 40 steps."""
    values: dict[str, object] = {"supervision": "oracle", "patience": 2, "max_steps": 40}
    values.update(fields)
    return tiny_config(data, out, **values)


def test_the_rule_stops_after_patience_validations_without_a_significant_fall() -> None:
    falling = [(1, 1.0), (2, 0.9), (3, 0.8)]
    assert RULE.reason(falling, 3) is None
    # 0.795 is below the best but by less than 1 %: it does not reset the patience.
    flat = [*falling, (4, 0.795), (5, 0.81)]
    reason = RULE.reason(flat, 5)
    assert reason is not None
    assert "for 2 validations" in reason
    assert "step 3" in reason
    assert RULE.stale(flat) == (2, 3, 0.8)


def test_the_rule_waits_for_its_minimum_and_always_stops_at_its_cap() -> None:
    flat = [(s, 1.0) for s in range(1, 6)]
    waiting = EarlyStopping(patience=2, min_delta=0.0, min_steps=10, max_steps=20)
    assert waiting.reason(flat, 5) is None
    assert waiting.reason(flat, 10) is not None
    falling = [(s, 1.0 / s) for s in range(1, 21)]
    reason = waiting.reason(falling, 20)
    assert reason is not None
    assert "cap of 20 steps (still improving)" in reason


def test_a_fixed_budget_turns_early_stopping_off(tmp_path: Path) -> None:
    base = {"data": "d", "supervision": "self", "out": "o"}
    assert TrainConfig.model_validate(base).early_stopping() is not None
    assert TrainConfig.model_validate({**base, "steps": 5}).early_stopping() is None
    assert TrainConfig.model_validate({**base, "epochs": 2}).early_stopping() is None
    with pytest.raises(ValueError, match="min_steps 9 exceeds max_steps 8"):
        TrainConfig.model_validate({**base, "min_steps": 9, "max_steps": 8})


def test_training_stops_when_validation_plateaus_and_keeps_the_best(
    sim_data: Path, tmp_path: Path
) -> None:
    # An lr this small leaves the weights as they are: validation is flat from the first check.
    stream = io.StringIO()
    result = train(_config(sim_data, tmp_path / "run", lr=1e-12), SMALL, stream=stream)
    assert result.step == 3  # the first validation counts, then 2 without a fall
    assert [s for s, _ in result.history] == [1, 2, 3]
    assert "validation loss has not improved by 1.0% for 2 validations" in result.stop_reason
    last = stream.getvalue().splitlines()[-1]
    assert last.startswith("stopped at step 3: validation loss has not improved")
    best = load_checkpoint(tmp_path / "run", "best").manifest
    assert best["val_loss"] == result.best_val == min(v for _, v in result.history)
    assert best["step"] == min(result.history, key=lambda h: h[1])[0]


def test_training_that_still_improves_stops_at_the_cap_with_its_best(
    sim_data: Path, tmp_path: Path
) -> None:
    config = _config(sim_data, tmp_path / "run", patience=1000, max_steps=6, val_every=2)
    result = train(config, SMALL, stream=io.StringIO())
    assert result.step == 6
    assert [s for s, _ in result.history] == [2, 4, 6]
    assert result.stop_reason.startswith("reached the cap of 6 steps")
    best = load_checkpoint(tmp_path / "run", "best").manifest
    assert best["val_loss"] == result.best_val
    assert json.loads((tmp_path / "run" / "last.json").read_text())["step"] == 6


def test_the_minimum_holds_off_a_plateau_and_the_minutes_cap_ends_the_run(
    sim_data: Path, tmp_path: Path
) -> None:
    held = train(_config(sim_data, tmp_path / "a", lr=1e-12, min_steps=5), SMALL, stream=None)
    assert held.step == 5
    timed = _config(sim_data, tmp_path / "b", patience=1000, max_minutes=1e-9)
    result = train(timed, SMALL, stream=io.StringIO())
    assert result.step == 1
    assert result.stop_reason == "reached the cap of 1e-09 minutes"


def test_a_fixed_budget_runs_exactly_its_steps(sim_data: Path, tmp_path: Path) -> None:
    config = _config(sim_data, tmp_path / "run", lr=1e-12, steps=7, val_every=None)
    result = train(config, SMALL, stream=io.StringIO())
    assert result.step == 7  # a flat validation would have stopped early stopping at 3
    assert result.stop_reason == "the fixed budget of 7 steps is done"
    assert [s for s, _ in result.history] == [7]  # one epoch is longer: validated at the end


def test_a_resumed_run_that_had_stopped_stays_stopped(sim_data: Path, tmp_path: Path) -> None:
    config = _config(sim_data, tmp_path / "run", lr=1e-12)
    train(config, SMALL, stream=io.StringIO())
    again = train(config.model_copy(update={"resume": True}), SMALL, stream=io.StringIO())
    assert again.step == 3
    assert "has not improved" in again.stop_reason


def test_the_command_refuses_stopping_flags_beside_a_fixed_budget() -> None:
    args = build_parser().parse_args(
        [
            "train",
            "flow",
            "--data",
            "d",
            "--supervision",
            "self",
            "--out",
            "o",
            "--steps",
            "3",
            "--patience",
            "4",
        ]
    )
    with pytest.raises(ConfigError, match="--patience apply to early stopping"):
        args.func(args)
