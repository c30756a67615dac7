"""The model manifest: what a published model is, in one small versioned JSON record.

A manifest names one model version and binds it to its weights (``model.safetensors``: size and
sha256), the architecture needed to rebuild it, a summary of its training data, its evaluation
metrics, when it was made and which key signed it. Its canonical form (sorted keys, no spaces,
ASCII, no NaN) is what the ed25519 signature covers (:mod:`shared.releases.signing`), so any
change of any byte of the record or of the weights is detected.

JSON form (``to_dict``)::

    {"schema_version": 1, "kind": "visc-model-manifest", "name": ..., "version": ...,
     "weights": {"file": "model.safetensors", "sha256": ..., "size": ...},
     "model_config": {...}, "training": {...}, "metrics": {...},
     "created_at": "2026-12-13T13:20:00Z", "signer": "<key id>", "signature": "<base64>"}
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any, Final

from shared import bounded_json
from shared.errors import InvalidInputError
from shared.ids import model_name, model_version, validate_sha256
from shared.releases.errors import ManifestError

SCHEMA_VERSION: Final = 1
KIND: Final = "visc-model-manifest"
WEIGHTS_FILE: Final = "model.safetensors"
MANIFEST_FILE: Final = "manifest.json"
#: Largest weights file a manifest may name (a guard against a forged size exhausting a disk).
MAX_WEIGHTS_BYTES: Final = 1 << 30
#: Largest JSON record (manifest, release, offer, round spec) parsed: a few KiB in practice.
MAX_RECORD_BYTES: Final = 1 << 20
#: Deepest nesting of arrays and objects in such a record (an offer nests about 4 levels).
MAX_RECORD_DEPTH: Final = 32
_RECORD_LIMITS: Final = bounded_json.JsonLimits(MAX_RECORD_BYTES, MAX_RECORD_DEPTH)

_FIELDS: Final = frozenset(
    {"schema_version", "kind", "name", "version", "weights", "model_config", "training",
     "metrics", "created_at", "signer", "signature"}
)  # fmt: skip


def utc_stamp(epoch_s: float) -> str:
    """``epoch_s`` as ``YYYY-MM-DDTHH:MM:SSZ``."""
    return datetime.fromtimestamp(epoch_s, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def canonical_json(value: Any, what: str = "manifest") -> bytes:
    """Sorted keys, no spaces, ASCII only, no NaN or infinity: one byte string per value."""
    try:
        text = json.dumps(
            value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
        )
    except (TypeError, ValueError) as err:
        raise ManifestError(f"{what}: not plain JSON (NaN, infinity, other types): {err}") from err
    return text.encode("ascii")


def parse_json(data: bytes, error: type[Exception], what: str) -> Any:
    """``data`` decoded as JSON, or ``error`` saying why not.

    The bytes may come from anyone (an offer off the network, a file on a vehicle's disk), so
    they go through the one bounded decoder (:mod:`shared.bounded_json`): at most
    :data:`MAX_RECORD_BYTES`, nested at most :data:`MAX_RECORD_DEPTH` levels (scanned before
    parsing), numbers bounded.
    """
    try:
        return bounded_json.decode(data, what, limits=_RECORD_LIMITS)
    except InvalidInputError as err:
        raise error(str(err)) from err


def check_record(
    doc: Any,
    kind: str,
    schema_version: int,
    fields: frozenset[str] | set[str],
    error: type[Exception],
    what: str,
) -> Mapping[str, Any]:
    """``doc`` as a record of this kind and schema with exactly ``fields``, or ``error``."""
    if not isinstance(doc, Mapping):
        raise error(f"{what}: expected a JSON object, got {type(doc).__name__}")
    if doc.get("kind") != kind or doc.get("schema_version") != schema_version:
        raise error(
            f"{what}: not a version-{schema_version} {kind} "
            f"(kind={doc.get('kind')!r}, schema_version={doc.get('schema_version')!r})"
        )
    unknown, missing = sorted(set(doc) - set(fields)), sorted(set(fields) - set(doc))
    if unknown or missing:
        raise error(f"{what}: unknown fields {unknown}, missing fields {missing}")
    return doc


@dataclass(frozen=True)
class WeightsInfo:
    """The weights file a manifest names: its file name, sha256 and size in bytes."""

    sha256: str
    size: int
    file: str = WEIGHTS_FILE

    def to_dict(self) -> dict[str, Any]:
        return {"file": self.file, "sha256": self.sha256, "size": self.size}


@dataclass(frozen=True)
class ModelManifest:
    """One model version's manifest; ``signer`` and ``signature`` are empty until signed."""

    name: str
    version: str
    weights: WeightsInfo
    model_config: Mapping[str, Any]
    training: Mapping[str, Any] = field(default_factory=dict)
    metrics: Mapping[str, Any] = field(default_factory=dict)
    created_at: str = ""
    signer: str = ""
    signature: str = ""

    def __post_init__(self) -> None:
        try:
            model_name(self.name)
            model_version(self.version)
            validate_sha256(self.weights.sha256)
        except InvalidInputError as err:
            raise ManifestError(f"model manifest: {err}") from err
        size = self.weights.size
        if isinstance(size, bool) or not isinstance(size, int) or not 0 < size <= MAX_WEIGHTS_BYTES:
            raise ManifestError(
                f"model manifest {self.name} {self.version}: weights size {size!r} is not an "
                f"integer in 1..{MAX_WEIGHTS_BYTES}"
            )
        if self.weights.file != WEIGHTS_FILE:
            raise ManifestError(
                f"model manifest {self.name} {self.version}: weights file must be {WEIGHTS_FILE}"
            )

    @property
    def signed(self) -> bool:
        """Whether the manifest carries a signer and a signature (not whether they verify)."""
        return bool(self.signer and self.signature)

    def body(self) -> dict[str, Any]:
        """The JSON form without ``signature``: what the signature covers."""
        return {
            "schema_version": SCHEMA_VERSION,
            "kind": KIND,
            "name": self.name,
            "version": self.version,
            "weights": self.weights.to_dict(),
            "model_config": dict(self.model_config),
            "training": dict(self.training),
            "metrics": dict(self.metrics),
            "created_at": self.created_at,
            "signer": self.signer,
        }

    def to_dict(self) -> dict[str, Any]:
        """The whole JSON form, signature included."""
        return {**self.body(), "signature": self.signature}

    def to_json(self) -> bytes:
        """The canonical bytes of the whole record (what ``manifest.json`` holds)."""
        return canonical_json(self.to_dict(), f"manifest {self.name} {self.version}")

    def with_signature(self, signer: str, signature: str) -> ModelManifest:
        """A copy carrying ``signer`` and ``signature``."""
        return replace(self, signer=signer, signature=signature)

    @classmethod
    def from_dict(cls, doc: Any, what: str = "model manifest") -> ModelManifest:
        """Parse the JSON form; unknown or missing fields and other versions are refused."""
        doc = check_record(doc, KIND, SCHEMA_VERSION, _FIELDS, ManifestError, what)
        weights = doc["weights"]
        strings = ("name", "version", "created_at", "signer", "signature")
        objects = ("model_config", "training", "metrics")
        if (
            not isinstance(weights, Mapping)
            or set(weights) != {"file", "sha256", "size"}
            or not all(isinstance(doc[k], str) for k in strings)
            or not all(isinstance(doc[k], Mapping) for k in objects)
        ):
            raise ManifestError(f"{what}: a field has the wrong type")
        return cls(
            name=doc["name"],
            version=doc["version"],
            weights=WeightsInfo(
                sha256=str(weights["sha256"]), size=weights["size"], file=str(weights["file"])
            ),
            model_config=dict(doc["model_config"]),
            training=dict(doc["training"]),
            metrics=dict(doc["metrics"]),
            created_at=doc["created_at"],
            signer=doc["signer"],
            signature=doc["signature"],
        )

    @classmethod
    def from_json(cls, data: bytes, what: str = "model manifest") -> ModelManifest:
        """Parse ``manifest.json`` bytes."""
        doc = parse_json(data, ManifestError, what)
        return cls.from_dict(doc, what)
