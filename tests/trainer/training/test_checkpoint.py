"""The radar flow network's checkpoints: round trip, the schema-1 layout, refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from radarflow.model import build_model
from shared.errors import InvalidInputError, NotFoundError
from tests.trainer.publishing.checkpoints import SMALL, make_run
from trainer.training import (
    CheckpointError,
    CheckpointNotFoundError,
    load_checkpoint,
    load_model,
    save_checkpoint,
)

SCHEMA1 = Path(__file__).parent / "schema1"


def _stepped(model: torch.nn.Module) -> torch.optim.Adam:
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for p in model.parameters():
        p.grad = torch.full_like(p, 0.01)
    opt.step()
    return opt


def test_a_checkpoint_round_trips_weights_optimizer_and_manifest(tmp_path: Path) -> None:
    torch.manual_seed(1)
    model = build_model(SMALL)
    opt = _stepped(model)
    fields = {"model_config": SMALL.to_dict(), "step": 5, "val_loss": 0.25}
    path = save_checkpoint(tmp_path, "last", model, opt, fields)
    assert path == tmp_path / "last.json"
    loaded, ckpt = load_model(tmp_path, "last")
    assert ckpt.step == 5
    assert ckpt.manifest["schema_version"] == 2
    assert ckpt.manifest["files"]["weights"]["name"] == "last.safetensors"
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value)
    fresh = torch.optim.Adam(build_model(SMALL).parameters(), lr=1.0)
    fresh.load_state_dict(ckpt.optimizer)
    assert fresh.param_groups[0]["lr"] == 1e-3
    for pid, state in opt.state_dict()["state"].items():
        for key, value in state.items():
            assert torch.equal(fresh.state_dict()["state"][pid][key], value)


def test_a_checkpoint_written_before_the_shared_format_still_loads() -> None:
    """``schema1/`` was written by the checkpoint code of 91a64de (schema 1)."""
    assert json.loads((SCHEMA1 / "best.json").read_text())["schema_version"] == 1
    model, ckpt = load_model(SCHEMA1)
    assert ckpt.model_config == SMALL
    assert ckpt.step == 1
    on_disk = load_file(str(SCHEMA1 / "best.safetensors"))
    assert on_disk.keys() == model.state_dict().keys()
    assert all(torch.equal(model.state_dict()[k], v) for k, v in on_disk.items())
    opt = torch.optim.Adam(model.parameters())
    opt.load_state_dict(ckpt.optimizer)
    assert all(float(s["step"]) == 1.0 for s in opt.state.values())
    assert len(opt.state) == len(list(model.parameters()))


def test_a_schema1_checkpoint_altered_is_still_refused(tmp_path: Path) -> None:
    shutil.copytree(SCHEMA1, tmp_path / "run")
    weights = tmp_path / "run" / "best.optim.safetensors"
    weights.write_bytes(weights.read_bytes()[:-4])
    with pytest.raises(CheckpointError, match="sha256"):
        load_checkpoint(tmp_path / "run")


def test_weights_that_do_not_fit_their_config_are_refused(tmp_path: Path) -> None:
    make_run(tmp_path)
    doc = json.loads((tmp_path / "best.json").read_text())
    doc["model_config"]["hidden"] = 16
    (tmp_path / "best.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="do not fit the model"):
        load_model(tmp_path)


def test_missing_and_foreign_checkpoints_are_errors_of_their_class(tmp_path: Path) -> None:
    with pytest.raises(CheckpointNotFoundError, match=str(tmp_path)) as gone:
        load_checkpoint(tmp_path)
    assert isinstance(gone.value, NotFoundError)
    make_run(tmp_path)
    doc = json.loads((tmp_path / "best.json").read_text())
    doc["kind"] = "odometry.odometer"
    (tmp_path / "best.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="not a visc-radar-flow-checkpoint") as bad:
        load_checkpoint(tmp_path / "best.json")
    assert isinstance(bad.value, InvalidInputError)
