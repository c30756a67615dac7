"""The one checkpoint format of every trained thing: safetensors files and a JSON manifest.

A checkpoint is a manifest (a JSON object) and the tensor files it names, all in one folder.
The manifest says what it is and what it holds::

    {"kind": "visc-radar-flow-checkpoint", "schema_version": 2, "code_version": "...",
     "files": {"weights": {"name": "best.safetensors", "sha256": "...", "bytes": 1234,
                           "tensors": {"conv.weight": {"dtype": "float32", "shape": [8, 3]}}},
               "optimizer": {...}},
     ...the trained thing's own fields (configs, step, losses, data summary)...}

``kind`` names the trained thing (the radar flow network, the inertial odometer); the file
names are the kind's own. Each tensor file is written atomically and durably
(:mod:`shared.files`) and the manifest last, so a crash mid-write never passes for a good
checkpoint. The reader checks everything the manifest says: its kind and schema version, each
file's size (bounded) and sha256, and each tensor's name, dtype and shape. No pickle anywhere.
torch and ``safetensors.torch`` are imported only inside the functions that handle tensors, so
importing :mod:`shared` stays light.

Schema version 1 is the layout written before this module: the same manifests without
``bytes`` and ``tensors`` (the radar flow network's, with sha256) or without ``files`` at all
(the odometer's, whose kind passes its fixed file names as ``legacy_files``). They still load.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from safetensors import SafetensorError

from shared import __version__
from shared.errors import InvalidInputError, NotFoundError, VISCError
from shared.files import write_atomic, write_text_atomic
from shared.ids import sha256_bytes

SCHEMA_VERSION = 2
LEGACY_SCHEMA_VERSION = 1
MAX_MANIFEST_BYTES = 16 * 1024 * 1024
MAX_TENSOR_FILE_BYTES = 4 * 1024 * 1024 * 1024

if TYPE_CHECKING:
    from torch import Tensor


class CheckpointInvalidError(InvalidInputError):
    """A checkpoint that is malformed, torn, altered or of another kind or schema."""


class CheckpointMissingError(NotFoundError):
    """No checkpoint manifest where one was asked for."""


@dataclass(frozen=True)
class CheckpointErrors:
    """The error classes a kind's reader raises (its own subclasses, for their exit codes)."""

    invalid: type[VISCError] = CheckpointInvalidError
    missing: type[VISCError] = CheckpointMissingError


@dataclass(frozen=True)
class StoredCheckpoint:
    """A checked checkpoint: its manifest and, per role (``weights``, ...), its tensors (CPU)."""

    path: Path
    manifest: dict[str, Any]
    tensors: dict[str, dict[str, Tensor]] = field(default_factory=dict)

    @property
    def schema_version(self) -> int:
        return int(self.manifest["schema_version"])


def _dtype_name(tensor: Tensor) -> str:
    return str(tensor.dtype).removeprefix("torch.")


def write_checkpoint(
    manifest_path: Path,
    kind: str,
    files: Mapping[str, tuple[str, Mapping[str, Tensor]]],
    fields: Mapping[str, Any],
) -> Path:
    """Write a checkpoint: per role a ``(file name, tensors)`` in the manifest's folder, then
    the manifest (``fields`` plus kind, schema and code version and the files); its path."""
    from safetensors.torch import save as save_tensors  # torch only where tensors are

    folder = manifest_path.parent
    folder.mkdir(parents=True, exist_ok=True)
    entries: dict[str, Any] = {}
    for role, (name, tensors) in files.items():
        cpu = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
        data = save_tensors(cpu)
        write_atomic(folder / name, data)
        entries[role] = {
            "name": name,
            "sha256": sha256_bytes(data),
            "bytes": len(data),
            "tensors": {
                k: {"dtype": _dtype_name(v), "shape": list(v.shape)} for k, v in cpu.items()
            },
        }
    doc = {
        **fields,
        "kind": kind,
        "schema_version": SCHEMA_VERSION,
        "code_version": __version__,
        "files": entries,
    }
    write_text_atomic(manifest_path, json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return manifest_path


def read_manifest(
    path: Path, kind: str, errors: CheckpointErrors = CheckpointErrors()
) -> dict[str, Any]:
    """The manifest at ``path``, checked to be a JSON object of ``kind`` and a known schema."""
    try:
        size = path.stat().st_size
    except FileNotFoundError as err:
        raise errors.missing(f"{path}: no such checkpoint manifest") from err
    except OSError as err:
        raise errors.invalid(f"{path}: cannot read the checkpoint manifest: {err}") from err
    if size > MAX_MANIFEST_BYTES:
        raise errors.invalid(f"{path}: checkpoint manifest of {size} bytes is too large")
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError) as err:
        raise errors.invalid(f"{path}: unreadable checkpoint manifest: {err}") from err
    if not isinstance(doc, dict):
        raise errors.invalid(f"{path}: a checkpoint manifest is a JSON object")
    found = (doc.get("kind"), doc.get("schema_version"))
    if found[0] != kind or found[1] not in (SCHEMA_VERSION, LEGACY_SCHEMA_VERSION):
        raise errors.invalid(
            f"{path}: not a {kind} checkpoint of schema {LEGACY_SCHEMA_VERSION} or "
            f"{SCHEMA_VERSION} (kind {found[0]!r}, schema {found[1]!r})"
        )
    return doc


def read_checkpoint(
    path: Path,
    kind: str,
    *,
    legacy_files: Mapping[str, str] | None = None,
    errors: CheckpointErrors = CheckpointErrors(),
    max_file_bytes: int = MAX_TENSOR_FILE_BYTES,
) -> StoredCheckpoint:
    """Read and check the checkpoint whose manifest is ``path``.

    Args:
        path: the manifest.
        kind: the kind it must be.
        legacy_files: role → file name for a schema-1 manifest without ``files`` (a missing
            one of these is simply not there).
        errors: the classes to raise.
        max_file_bytes: the largest tensor file read.

    Raises:
        errors.missing: no manifest at ``path``.
        errors.invalid: anything else wrong, with the path of the part that is.
    """
    manifest = read_manifest(path, kind, errors)
    entries = manifest.get("files")
    if entries is None and legacy_files is not None and manifest["schema_version"] == 1:
        entries = {r: {"name": n} for r, n in legacy_files.items() if (path.parent / n).is_file()}
    if not isinstance(entries, dict):
        raise errors.invalid(f"{path}: the checkpoint manifest names no files")
    tensors = {
        role: _read_file(path, role, entry, manifest["schema_version"], errors, max_file_bytes)
        for role, entry in entries.items()
    }
    return StoredCheckpoint(path, manifest, tensors)


def _read_file(
    manifest: Path,
    role: str,
    entry: Any,
    schema: int,
    errors: CheckpointErrors,
    max_bytes: int,
) -> dict[str, Tensor]:
    """One tensor file, checked against its manifest entry (everything that entry states)."""
    from safetensors.torch import load as load_tensors

    name = entry.get("name") if isinstance(entry, dict) else None
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise errors.invalid(f"{manifest}: bad file entry for {role!r}: {entry!r}")
    if schema >= SCHEMA_VERSION and not {"sha256", "bytes", "tensors"} <= entry.keys():
        raise errors.invalid(f"{manifest}: file entry {role!r} lacks sha256, bytes or tensors")
    file = manifest.parent / name
    try:
        size = file.stat().st_size
        if size > max_bytes:
            raise errors.invalid(f"{file}: {size} bytes, more than the {max_bytes} allowed")
        data = file.read_bytes()
    except FileNotFoundError as err:
        raise errors.invalid(f"{manifest}: {file} is missing") from err
    except OSError as err:
        raise errors.invalid(f"{file}: cannot read: {err}") from err
    if "sha256" in entry and sha256_bytes(data) != entry["sha256"]:
        raise errors.invalid(
            f"{file} does not match its sha256 in {manifest} (torn or altered: {len(data)} "
            f"bytes, the manifest says {entry.get('bytes', 'nothing')})"
        )
    if "bytes" in entry and len(data) != entry["bytes"]:
        raise errors.invalid(f"{file}: {len(data)} bytes where {manifest} says {entry['bytes']}")
    try:
        tensors = load_tensors(data)
    except (SafetensorError, ValueError) as err:
        raise errors.invalid(f"{file}: not a readable safetensors file: {err}") from err
    if "tensors" in entry:
        _check_specs(file, tensors, entry["tensors"], errors)
    return tensors


def _check_specs(
    file: Path, tensors: dict[str, Tensor], specs: Any, errors: CheckpointErrors
) -> None:
    if not isinstance(specs, dict):
        raise errors.invalid(f"{file}: its manifest's tensor list is not an object")
    if set(specs) != set(tensors):
        missing, extra = sorted(set(specs) - set(tensors)), sorted(set(tensors) - set(specs))
        raise errors.invalid(
            f"{file}: tensors differ from the manifest (missing {missing}, unexpected {extra})"
        )
    for key, tensor in tensors.items():
        spec = specs[key]
        found = {"dtype": _dtype_name(tensor), "shape": list(tensor.shape)}
        if not isinstance(spec, dict) or {k: spec.get(k) for k in found} != found:
            raise errors.invalid(f"{file}: tensor {key!r} is {found}, the manifest says {spec}")


def flatten_optimizer(state: dict[str, Any]) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """An optimizer ``state_dict`` as tensors (``"{param}.{key}"``) plus a JSON-ready rest."""
    from torch import Tensor

    tensors: dict[str, Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entries in state["state"].items():
        for key, value in entries.items():
            if isinstance(value, Tensor):
                tensors[f"{pid}.{key}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[key] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def unflatten_optimizer(
    tensors: Mapping[str, Tensor], rest: Mapping[str, Any], *, scalars_as_tensors: bool = False
) -> dict[str, Any]:
    """The inverse of :func:`flatten_optimizer`. ``scalars_as_tensors`` turns the JSON scalars
    into float32 tensors (the odometer's schema-1 checkpoints kept Adam's ``step`` there)."""
    import torch

    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    for pid, entries in rest.get("scalars", {}).items():
        if scalars_as_tensors:
            entries = {k: torch.tensor(v, dtype=torch.float32) for k, v in entries.items()}
        state.setdefault(int(pid), {}).update(entries)
    return {"state": state, "param_groups": rest["param_groups"]}
