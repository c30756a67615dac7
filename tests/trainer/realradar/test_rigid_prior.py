"""``visc train real --rigid-prior doppler``: the init's weights under the Doppler rigid prior,
trained and saved so that every reader of the run gets the prior back."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
import pytest
import torch

from radarflow.model import build_model
from tests.trainer.realradar.scenes import TINY, tiny_run, write_pairs
from trainer.evaluation import classical_flow
from trainer.realradar import FinetuneConfig, finetune, read_pairs, with_rigid_prior
from trainer.realradar.evaluation import real_model_predictor
from trainer.training import load_checkpoint, load_model
from visc.cli import main


def test_with_rigid_prior_keeps_the_weights_and_sets_only_the_prior() -> None:
    torch.manual_seed(0)
    model = build_model(TINY)
    assert with_rigid_prior(model, None) is model
    assert with_rigid_prior(model, "none") is model
    prior = with_rigid_prior(model, "doppler")
    assert prior.config.rigid_prior == "doppler"
    assert prior.training
    assert prior.config == dataclasses.replace(TINY, rigid_prior="doppler")
    for (name, a), (_, b) in zip(
        model.state_dict().items(), prior.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name


def test_a_run_trained_with_the_prior_saves_it_and_its_model_predicts_the_baselines_motion(
    tmp_path: Path,
) -> None:
    train = write_pairs(tmp_path / "train", range(3))
    val = write_pairs(tmp_path / "val", range(10, 12))
    init = tiny_run(tmp_path / "init")
    out = tmp_path / "ft"
    config = FinetuneConfig(
        init=str(init),
        data=str(train),
        val=str(val),
        out=str(out),
        steps=2,
        batch_size=2,
        val_every=2,
        log_every=2,
        device="cpu",
        rigid_prior="doppler",
    )
    finetune(config, stream=io.StringIO())
    ckpt = load_checkpoint(out, "last")
    assert ckpt.model_config.rigid_prior == "doppler"
    assert ckpt.manifest["train_config"]["rigid_prior"] == "doppler"
    model, _ = load_model(out, "last")
    pair = read_pairs(val)[0]
    pred = real_model_predictor(model)(pair)
    base = classical_flow(pair.pc1, pair.pc2, pair.dt)
    np.testing.assert_allclose(pred.T_21, base.T_21, atol=1e-6)


def test_the_command_with_zero_steps_saves_the_init_weights_under_the_prior(
    tmp_path: Path,
) -> None:
    train = write_pairs(tmp_path / "train", range(2))
    val = write_pairs(tmp_path / "val", range(10, 11))
    init = tiny_run(tmp_path / "init")
    out = tmp_path / "ft"
    argv = ["train", "real", "--init", str(init), "--data", str(train), "--val", str(val)]
    argv += ["--out", str(out), "--steps", "0", "--device", "cpu"]
    assert main([*argv, "--rigid-prior", "doppler"]) == 0
    best = load_checkpoint(out, "best")
    assert best.model_config == dataclasses.replace(TINY, rigid_prior="doppler")
    assert best.step == 0
    before = load_checkpoint(init, "best").weights
    assert all(torch.equal(before[k], best.weights[k]) for k in before)


@pytest.mark.parametrize("prior", ["checked", "checked-radial"])
def test_a_run_trained_with_a_checked_prior_learns_and_saves_it(tmp_path: Path, prior: str) -> None:
    train = write_pairs(tmp_path / "train", range(3))
    val = write_pairs(tmp_path / "val", range(10, 12))
    init = tiny_run(tmp_path / "init")
    out = tmp_path / "ft"
    argv = ["train", "real", "--init", str(init), "--data", str(train), "--val", str(val)]
    argv += ["--out", str(out), "--steps", "2", "--batch-size", "2", "--val-every", "2"]
    assert main([*argv, "--device", "cpu", "--rigid-prior", prior]) == 0
    last = load_checkpoint(out, "last")
    assert last.model_config == dataclasses.replace(TINY, rigid_prior=prior)
    before = load_checkpoint(init, "best").weights
    assert any(not torch.equal(before[k], last.weights[k]) for k in before)  # it trained
    model, _ = load_model(out, "last")
    pair = read_pairs(val)[0]
    pred = real_model_predictor(model)(pair)
    assert np.isfinite(pred.flow).all()
    assert pred.flow.shape == (len(pair.pc1), 3)
