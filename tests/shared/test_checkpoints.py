"""The one checkpoint format: what it writes, what its reader checks and refuses."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from shared.checkpoints import (
    SCHEMA_VERSION,
    CheckpointErrors,
    CheckpointInvalidError,
    CheckpointMissingError,
    flatten_optimizer,
    read_checkpoint,
    unflatten_optimizer,
    write_checkpoint,
)
from shared.errors import ConfigError, InvalidInputError, NotFoundError
from shared.ids import sha256_bytes, sha256_file

KIND = "test.thing"


def _tensors() -> dict[str, torch.Tensor]:
    return {
        "w": torch.arange(6, dtype=torch.float32).reshape(2, 3),
        "count": torch.tensor(7, dtype=torch.int64),
        "half": torch.ones(4, dtype=torch.float16),
    }


def _write(tmp_path: Path) -> Path:
    files = {"weights": ("w.safetensors", _tensors()), "extra": ("e.safetensors", {})}
    return write_checkpoint(tmp_path / "ck.json", KIND, files, {"step": 3})


def _edit(path: Path, change: dict[str, object]) -> None:
    doc = json.loads(path.read_text())
    doc.update(change)
    path.write_text(json.dumps(doc))


def test_a_checkpoint_round_trips_its_tensors_and_fields(tmp_path: Path) -> None:
    path = _write(tmp_path)
    stored = read_checkpoint(path, KIND)
    assert stored.path == path
    assert stored.schema_version == SCHEMA_VERSION
    assert stored.manifest["step"] == 3
    assert stored.manifest["kind"] == KIND
    assert set(stored.tensors) == {"weights", "extra"}
    for key, value in _tensors().items():
        assert torch.equal(stored.tensors["weights"][key], value)
        assert stored.tensors["weights"][key].dtype == value.dtype
    entry = stored.manifest["files"]["weights"]
    assert entry["bytes"] == (tmp_path / "w.safetensors").stat().st_size
    assert entry["tensors"]["w"] == {"dtype": "float32", "shape": [2, 3]}
    assert entry["tensors"]["count"] == {"dtype": "int64", "shape": []}
    assert stored.tensors["extra"] == {}


@pytest.mark.parametrize(
    "spoil",
    [
        lambda b: b[:-8],  # truncated
        lambda b: b[:-1] + bytes([b[-1] ^ 1]),  # one bit flipped
        lambda b: b + b"\0",  # grown
    ],
    ids=["truncated", "flipped", "grown"],
)
def test_a_torn_or_altered_tensor_file_is_refused_naming_it(tmp_path: Path, spoil: object) -> None:
    path = _write(tmp_path)
    file = tmp_path / "w.safetensors"
    file.write_bytes(spoil(file.read_bytes()))  # type: ignore[operator]
    with pytest.raises(CheckpointInvalidError, match="sha256") as caught:
        read_checkpoint(path, KIND)
    assert str(file) in str(caught.value)


def test_tensors_that_differ_from_the_manifest_are_refused(tmp_path: Path) -> None:
    path = _write(tmp_path)
    doc = json.loads(path.read_text())
    doc["files"]["weights"]["tensors"]["w"]["shape"] = [3, 2]
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointInvalidError, match=r"'w' is .*manifest says"):
        read_checkpoint(path, KIND)
    doc["files"]["weights"]["tensors"]["w"] = {"dtype": "float64", "shape": [2, 3]}
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointInvalidError, match="float64"):
        read_checkpoint(path, KIND)
    del doc["files"]["weights"]["tensors"]["w"]
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointInvalidError, match=r"unexpected \['w'\]"):
        read_checkpoint(path, KIND)


def test_a_file_rewritten_with_its_manifest_entry_still_has_to_match_the_tensor_list(
    tmp_path: Path,
) -> None:
    path = _write(tmp_path)
    save_file({"other": torch.zeros(2)}, str(tmp_path / "w.safetensors"))
    doc = json.loads(path.read_text())
    entry = doc["files"]["weights"]
    data = (tmp_path / "w.safetensors").read_bytes()
    entry["sha256"], entry["bytes"] = sha256_bytes(data), len(data)
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointInvalidError, match=r"missing \['count', 'half', 'w'\]"):
        read_checkpoint(path, KIND)


def test_a_missing_manifest_is_not_found_and_a_missing_tensor_file_is_invalid(
    tmp_path: Path,
) -> None:
    with pytest.raises(CheckpointMissingError, match="no such checkpoint") as caught:
        read_checkpoint(tmp_path / "none.json", KIND)
    assert isinstance(caught.value, NotFoundError)
    assert str(tmp_path / "none.json") in str(caught.value)
    path = _write(tmp_path)
    (tmp_path / "e.safetensors").unlink()
    with pytest.raises(CheckpointInvalidError, match=r"e\.safetensors is missing") as bad:
        read_checkpoint(path, KIND)
    assert isinstance(bad.value, InvalidInputError)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"kind": "other.thing"}, "not a test.thing checkpoint of schema"),
        ({"schema_version": 3}, "schema 3"),
        ({"files": [1]}, "names no files"),
        ({"files": {"weights": {"name": "../w.safetensors"}}}, "bad file entry"),
        ({"files": {"weights": {"name": "w.safetensors"}}}, "lacks sha256, bytes or tensors"),
    ],
)
def test_a_manifest_of_another_kind_schema_or_shape_is_refused(
    tmp_path: Path, change: dict[str, object], message: str
) -> None:
    path = _write(tmp_path)
    _edit(path, change)
    with pytest.raises(CheckpointInvalidError, match=message):
        read_checkpoint(path, KIND)


def test_an_unreadable_or_non_object_manifest_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "ck.json"
    path.write_text('{"kind": ')
    with pytest.raises(CheckpointInvalidError, match="unreadable"):
        read_checkpoint(path, KIND)
    path.write_text("[1, 2]")
    with pytest.raises(CheckpointInvalidError, match="JSON object"):
        read_checkpoint(path, KIND)


def test_a_tensor_file_over_the_bound_is_not_read(tmp_path: Path) -> None:
    path = _write(tmp_path)
    with pytest.raises(CheckpointInvalidError, match="more than the 16 allowed"):
        read_checkpoint(path, KIND, max_file_bytes=16)


def test_a_kind_raises_its_own_error_classes(tmp_path: Path) -> None:
    class MineError(InvalidInputError):
        pass

    class GoneError(ConfigError):
        pass

    errors = CheckpointErrors(invalid=MineError, missing=GoneError)
    with pytest.raises(GoneError):
        read_checkpoint(tmp_path / "none.json", KIND, errors=errors)
    path = _write(tmp_path)
    _edit(path, {"kind": "x"})
    with pytest.raises(MineError):
        read_checkpoint(path, KIND, errors=errors)


def test_a_schema_1_manifest_loads_with_what_it_states(tmp_path: Path) -> None:
    """The layout before the shared format: sha256 only, or no files at all (legacy names)."""
    save_file(_tensors(), str(tmp_path / "w.safetensors"))
    sha = sha256_file(tmp_path / "w.safetensors")
    path = tmp_path / "ck.json"
    doc = {"kind": KIND, "schema_version": 1, "files": {"weights": {"name": "w.safetensors"}}}
    doc["files"]["weights"]["sha256"] = sha
    path.write_text(json.dumps(doc))
    assert torch.equal(read_checkpoint(path, KIND).tensors["weights"]["w"], _tensors()["w"])
    path.write_text(json.dumps({"kind": KIND, "schema_version": 1}))
    legacy = {"weights": "w.safetensors", "optimizer": "absent.safetensors"}
    stored = read_checkpoint(path, KIND, legacy_files=legacy)
    assert set(stored.tensors) == {"weights"}
    with pytest.raises(CheckpointInvalidError, match="names no files"):
        read_checkpoint(path, KIND)
    (tmp_path / "w.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CheckpointInvalidError, match="not a readable safetensors"):
        read_checkpoint(path, KIND, legacy_files=legacy)


def test_an_optimizer_state_flattens_and_restores_exactly() -> None:
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    model(torch.randn(4, 3)).sum().backward()
    opt.step()
    tensors, rest = flatten_optimizer(opt.state_dict())
    assert {"0.step", "0.exp_avg", "1.exp_avg_sq"} <= tensors.keys()
    json.dumps(rest)  # the rest is JSON-ready
    other = torch.optim.Adam(torch.nn.Linear(3, 2).parameters(), lr=1.0)
    other.load_state_dict(unflatten_optimizer(tensors, json.loads(json.dumps(rest))))
    assert other.param_groups[0]["lr"] == 1e-2
    for pid, state in opt.state_dict()["state"].items():
        for key, value in state.items():
            assert torch.equal(other.state_dict()["state"][pid][key], value)


def test_json_scalars_can_come_back_as_tensors() -> None:
    rest = {"param_groups": [], "scalars": {"0": {"step": 4.0}}}
    state = unflatten_optimizer({}, rest, scalars_as_tensors=True)
    assert torch.equal(state["state"][0]["step"], torch.tensor(4.0))
    assert unflatten_optimizer({}, rest)["state"][0]["step"] == 4.0
