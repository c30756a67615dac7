"""Issue 17's opt-in training options: L_dyn on the tracked movers only, and the lr drop."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DistributedSampler

from radarflow.data import PairSample, batch_loss, collate, with_dyn_labels
from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import build_model
from shared.errors import ConfigError
from tests.trainer.training.runs import SMALL, tiny_command, tiny_config
from trainer.data import PairDataset, find_logs, split_by_log
from trainer.training import TrainConfig, load_checkpoint, train, validate
from trainer.training.config import OPT_IN
from trainer.training.step import optimizer_step

# The train_config fields every manifest held before the opt-in fields existed (schema 1).
FIELDS = {
    "schema_version", "data", "supervision", "out", "steps", "epochs", "patience", "min_delta",
    "min_steps", "max_steps", "max_minutes", "batch_size", "lr", "weight_decay", "grad_clip",
    "seed", "val_fraction", "val_every", "max_points", "log_every", "device", "resume",
}  # fmt: skip


def test_tracked_keeps_exactly_the_dynamic_flows_without_an_optical_target(sim_data: Path) -> None:
    samples = PairDataset.from_logs(find_logs(sim_data), "visc", 512).samples
    kept = dropped = 0
    for s in samples:
        assert with_dyn_labels(s, "all") is s
        t, u = s.targets, with_dyn_labels(s, "tracked").targets
        assert t is not None
        assert u is not None
        want = t.dyn_valid & ~t.optical_valid
        np.testing.assert_array_equal(u.dyn_valid, want)
        np.testing.assert_array_equal(u.dyn_flow[want], t.dyn_flow[want])
        assert not u.dyn_flow[~want].any()
        for name in ("optical_valid", "optical_flow", "seg_valid", "dynamic", "confidence"):
            np.testing.assert_array_equal(getattr(u, name), getattr(t, name))
        kept += int(want.sum())
        dropped += int((t.dyn_valid & t.optical_valid).sum())
    assert kept > 0  # the drive has movers of both origins
    assert dropped > 0


def test_the_loop_trains_on_the_tracked_targets_only(sim_data: Path, tmp_path: Path) -> None:
    runs = {  # 512 points: the first 64 of each cloud carry no dynamic flow here
        d: train(
            tiny_config(sim_data, tmp_path / d, steps=2, dyn_labels=d, max_points=512),
            SMALL,
            stream=io.StringIO(),
        )
        for d in ("all", "tracked")
    }
    assert runs["all"].history != runs["tracked"].history
    manifest = json.loads((tmp_path / "tracked" / "last.json").read_text())
    assert manifest["train_config"]["dyn_labels"] == "tracked"


def test_defaults_write_the_manifest_fields_of_before(sim_data: Path, tmp_path: Path) -> None:
    config = tiny_config(sim_data, tmp_path / "run", steps=2)
    train(config, SMALL, stream=io.StringIO())
    text = (tmp_path / "run" / "last.json").read_text()
    manifest = json.loads(text)
    assert set(manifest["train_config"]) == FIELDS
    assert "lr_drop" not in manifest
    assert all(k not in text for k in OPT_IN)
    # A manifest of before (no opt-in fields) reads back as the defaults.
    assert TrainConfig.model_validate(manifest["train_config"]) == config


def test_the_lr_drop_goes_on_once_from_best_at_the_lower_rate(
    sim_data: Path, tmp_path: Path
) -> None:
    plain = train(tiny_config(sim_data, tmp_path / "plain"), SMALL, stream=io.StringIO())
    assert plain.step < 30  # patience ended it
    stream = io.StringIO()
    dropped = train(tiny_config(sim_data, tmp_path / "drop", lr_drop=0.25), SMALL, stream=stream)
    # Until the drop it is the plain run; then it goes on from the plain run's best.
    assert dropped.history[: len(plain.history)] == plain.history
    assert dropped.step > plain.step
    best_step = min(plain.history, key=lambda h: h[1])[0]
    last = load_checkpoint(tmp_path / "drop", "last")
    assert last.manifest["lr_drop"] == {"at_step": plain.step, "from_step": best_step, "lr": 7.5e-4}
    assert last.optimizer["param_groups"][0]["lr"] == pytest.approx(7.5e-4)
    assert f"lr drop at step {plain.step}" in stream.getvalue()
    assert stream.getvalue().count("lr drop") == 1
    assert "validation loss has not improved" in dropped.stop_reason or dropped.step == 30


def test_the_lr_drop_needs_early_stopping(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="lr_drop"):
        tiny_config(tmp_path, tmp_path / "run", steps=3, lr_drop=0.1)


def test_after_the_drop_the_next_step_starts_from_best(sim_data: Path, tmp_path: Path) -> None:
    plain = train(tiny_config(sim_data, tmp_path / "plain"), SMALL, stream=io.StringIO())
    capped = tiny_config(sim_data, tmp_path / "drop", lr_drop=0.25, max_steps=plain.step + 1)
    dropped = train(capped, SMALL, stream=io.StringIO())
    assert dropped.step == plain.step + 1
    # By hand: best's weights and Adam state, the lower rate, the loop's batch of that step.
    best = load_checkpoint(tmp_path / "plain", "best")
    model = build_model(SMALL)
    model.load_state_dict(best.weights)
    optimizer = torch.optim.Adam(model.parameters(), lr=capped.lr)
    optimizer.load_state_dict(best.optimizer)
    for group in optimizer.param_groups:
        group["lr"] *= 0.25
    train_logs, val_logs = split_by_log(find_logs(sim_data), capped.val_fraction, capped.seed)
    train_set = PairDataset.from_logs(train_logs, "visc", capped.max_points)
    sampler: DistributedSampler[PairSample] = DistributedSampler(
        train_set, num_replicas=1, rank=0, shuffle=True, seed=3
    )
    per_epoch = math.ceil(len(train_set) / capped.batch_size)
    sampler.set_epoch(plain.step // per_epoch)
    order = [int(i) for i in sampler]  # type: ignore[call-overload]  # yields indices
    start = (plain.step % per_epoch) * capped.batch_size
    objective = VISCObjective(LossConfig())
    model.train()
    batch = collate([train_set[i] for i in order[start : start + capped.batch_size]])
    optimizer_step(optimizer, batch_loss(model, objective, batch).total, model.parameters(), 10.0)
    val_set = PairDataset.from_logs(val_logs, "visc", capped.max_points)
    val = validate(model, objective, val_set, capped.batch_size, torch.device("cpu"))
    assert dropped.history[-1] == (plain.step + 1, pytest.approx(val, rel=1e-6))


def test_the_command_trains_with_both_options(sim_data: Path, tmp_path: Path) -> None:
    both = ["--max-steps", "30", "--dyn-labels", "tracked", "--lr-drop", "0.5", "--drop-steps", "2"]
    manifest = tiny_command(sim_data, tmp_path / "run", "visc", *both)
    assert isinstance(manifest["train_config"], dict)
    assert manifest["train_config"]["dyn_labels"] == "tracked"
    assert manifest["train_config"]["lr_drop"] == 0.5
    assert "lr_drop" in manifest
    with pytest.raises(ConfigError, match="--lr-drop apply to early stopping"):
        tiny_command(sim_data, tmp_path / "fixed", "visc", "--steps", "3", "--lr-drop", "0.5")


def test_a_run_resumed_after_the_drop_goes_on_as_an_unbroken_one(
    sim_data: Path, tmp_path: Path
) -> None:
    config = tiny_config(sim_data, tmp_path / "a", lr_drop=0.25)
    straight = train(config, SMALL, stream=io.StringIO())
    plain_stop = straight.history[-1][0]
    last_a = load_checkpoint(tmp_path / "a", "last")
    broken = tiny_config(
        sim_data, tmp_path / "b", lr_drop=0.25, max_steps=last_a.manifest["lr_drop"]["at_step"] + 1
    )
    train(broken, SMALL, stream=io.StringIO())
    resumed = train(
        broken.model_copy(update={"max_steps": 30, "resume": True}), SMALL, stream=io.StringIO()
    )
    assert resumed.history == straight.history
    assert resumed.step == plain_stop
    last_b = load_checkpoint(tmp_path / "b", "last")
    assert last_b.manifest["lr_drop"] == last_a.manifest["lr_drop"]
    assert all(torch.equal(last_a.weights[k], last_b.weights[k]) for k in last_a.weights)


def test_no_drop_at_the_cap_and_a_resume_with_a_higher_cap_drops(
    sim_data: Path, tmp_path: Path
) -> None:
    plain = train(tiny_config(sim_data, tmp_path / "plain"), SMALL, stream=io.StringIO())
    stream = io.StringIO()
    capped = tiny_config(sim_data, tmp_path / "run", lr_drop=0.25, max_steps=plain.step)
    assert train(capped, SMALL, stream=stream).history == plain.history
    assert "lr drop" not in stream.getvalue()
    stream = io.StringIO()
    again = capped.model_copy(update={"max_steps": 30, "resume": True})
    resumed = train(again, SMALL, stream=stream)
    assert f"lr drop at step {plain.step}" in stream.getvalue()
    assert resumed.step > plain.step
