"""The odometer's checkpoints: round trip, the schema-1 layout, refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from odometry.odometer import (
    InertialOdometer,
    OdometerCheckpointError,
    OdometerCheckpointInvalidError,
    OdometerConfig,
    load_checkpoint,
    load_optimizer_state,
    save_checkpoint,
)
from odometry.odometer.checkpoint import save_calibration
from shared.errors import InvalidInputError, NotFoundError

SMALL = OdometerConfig(hidden=4, layers=1)
SCHEMA1 = Path(__file__).parent / "schema1"


def _stepped(model: InertialOdometer) -> torch.optim.AdamW:
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    for p in model.parameters():
        p.grad = torch.full_like(p, 0.01)
    opt.step()
    return opt


def _same_state(a: torch.optim.Optimizer, b: torch.optim.Optimizer) -> bool:
    sa, sb = a.state_dict()["state"], b.state_dict()["state"]
    return sa.keys() == sb.keys() and all(
        torch.equal(torch.as_tensor(sb[p][k]), torch.as_tensor(v))
        for p in sa
        for k, v in sa[p].items()
    )


def test_a_checkpoint_round_trips_model_metadata_and_optimizer(tmp_path: Path) -> None:
    torch.manual_seed(2)
    model = InertialOdometer(SMALL)
    opt = _stepped(model)
    save_checkpoint(tmp_path, model, opt, {"epoch": 3})
    loaded, meta = load_checkpoint(tmp_path)
    assert meta["epoch"] == 3
    assert meta["schema_version"] == 2
    assert set(meta["files"]) == {"weights", "optimizer"}
    assert loaded.config.hidden == SMALL.hidden
    assert tuple(loaded.config.input_scale) == SMALL.input_scale
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in model.state_dict().items())
    fresh = torch.optim.AdamW(loaded.parameters(), lr=1e-3)
    load_optimizer_state(tmp_path, fresh, meta)
    assert _same_state(opt, fresh)


def test_a_checkpoint_written_before_the_shared_format_still_loads(tmp_path: Path) -> None:
    """``schema1/`` was written by the checkpoint code of 91a64de (schema 1, no ``files``)."""
    shutil.copytree(SCHEMA1, tmp_path / "ckpt")
    path = tmp_path / "ckpt"
    model, meta = load_checkpoint(path)
    assert meta["schema_version"] == 1
    assert model.config.hidden == SMALL.hidden
    assert tuple(model.config.input_scale) == SMALL.input_scale
    on_disk = load_file(str(path / "model.safetensors"))
    assert all(torch.equal(model.state_dict()[k], v) for k, v in on_disk.items())
    fresh = InertialOdometer(SMALL)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    load_optimizer_state(path, opt, meta)
    assert all(s["step"] == torch.tensor(1.0) for s in opt.state.values())
    assert _same_state(_stepped(fresh), opt)
    save_calibration(path, {"variance_scale": [1.0, 1.0, 1.0]})
    _, meta = load_checkpoint(path)
    assert meta["calibration"] == {"variance_scale": [1.0, 1.0, 1.0]}
    assert meta["schema_version"] == 1


def test_resuming_needs_optimizer_state(tmp_path: Path) -> None:
    model = InertialOdometer(SMALL)
    save_checkpoint(tmp_path, model, None, {})
    loaded, meta = load_checkpoint(tmp_path)
    with pytest.raises(OdometerCheckpointError, match="no optimizer state"):
        load_optimizer_state(tmp_path, torch.optim.AdamW(loaded.parameters()), meta)


def test_a_torn_or_mismatched_checkpoint_is_invalid_input(tmp_path: Path) -> None:
    save_checkpoint(tmp_path, InertialOdometer(SMALL), None, {})
    weights = tmp_path / "model.safetensors"
    good = weights.read_bytes()
    weights.write_bytes(good[:-8])
    with pytest.raises(OdometerCheckpointInvalidError, match="sha256") as torn:
        load_checkpoint(tmp_path)
    assert isinstance(torn.value, InvalidInputError)
    assert isinstance(torn.value, OdometerCheckpointError)
    assert torn.value.exit_code == InvalidInputError.exit_code
    assert str(weights) in str(torn.value)
    weights.write_bytes(good)
    doc = json.loads((tmp_path / "checkpoint.json").read_text())
    doc["model_config"]["hidden"] = 8
    (tmp_path / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(OdometerCheckpointInvalidError, match="do not fit the config"):
        load_checkpoint(tmp_path)


def test_a_missing_checkpoint_is_not_found(tmp_path: Path) -> None:
    with pytest.raises(OdometerCheckpointError, match="not an odometer checkpoint") as gone:
        load_checkpoint(tmp_path)
    assert gone.value.exit_code == NotFoundError.exit_code
    assert not isinstance(gone.value, OdometerCheckpointInvalidError)
