"""What an update was trained on: the label shards used and the quality of their labels.

A federated VISC update names each label shard it trained on (:class:`ShardUse`: the log it was
made from, the shard file's sha256, the radar frame pairs used) and the label quality of those
pairs (:class:`LabelQuality`), so ``n_pairs``, which weights the average, is no longer only the
vehicle's claim: it must equal the sum of the shards' pairs, and ingest can check the log ids
against the catalog for a vehicle whose logs it stores. Both are optional in the request (an
update of an L_self round, or from an older vehicle, carries neither).

Wire form (inside the signed attachment)::

    "shards": [{"log_id": "...", "shard_sha256": "<64 hex>", "pairs": 40}, ...]
    "label_quality": {"labelled_share": 0.93, "flags": {"camera_blind": 3, ...}}
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from shared.federated.errors import FedRecordError
from shared.federated.fields import float_field, id_field, int_field, sha_field

#: Shards one update may name at most (the attachment is bounded at 64 KiB; 128 entries of
#: about 150 bytes each leave room for everything else).
MAX_UPDATE_SHARDS: Final = 128
#: Label flag names one update may count at most.
MAX_QUALITY_FLAGS: Final = 16

_SHARD_KEYS: Final = frozenset({"log_id", "shard_sha256", "pairs"})
_QUALITY_KEYS: Final = frozenset({"labelled_share", "flags"})


@dataclass(frozen=True)
class ShardUse:
    """One label shard trained on: its log, the shard file's sha256, the pairs used (>= 1)."""

    log_id: str
    shard_sha256: str
    pairs: int

    def __post_init__(self) -> None:
        shard_from_json(self.to_json(), "shard")  # the same checks as the wire's

    def to_json(self) -> dict[str, Any]:
        return {"log_id": self.log_id, "shard_sha256": self.shard_sha256, "pairs": self.pairs}


@dataclass(frozen=True)
class LabelQuality:
    """The labels trained on: the labelled share (in [0, 1]) and pairs per label flag.

    Attributes:
        labelled_share: of the radar frame pairs the vehicle considered, the share that had
            usable labels.
        flags: flag name (``shared.labels.FLAG_NAMES``) -> trained pairs carrying that flag.
    """

    labelled_share: float
    flags: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        quality_from_json(self.to_json(), "label quality")

    def to_json(self) -> dict[str, Any]:
        return {"labelled_share": self.labelled_share, "flags": dict(self.flags)}


def _mapping(value: Any, keys: frozenset[str], what: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise FedRecordError(f"{what}: expected a JSON object, got {type(value).__name__}")
    unknown = sorted(str(k) for k in value if k not in keys)
    if unknown:
        raise FedRecordError(f"{what}: unknown fields {unknown[:4]}")
    return value


def shard_from_json(doc: Any, what: str) -> tuple[str, str, int]:
    """A shard entry's checked ``(log_id, shard_sha256, pairs)``."""
    fields = _mapping(doc, _SHARD_KEYS, what)
    return (
        id_field(fields, "log_id", "log id", what),
        sha_field(fields, "shard_sha256", what),
        int_field(fields, "pairs", 1, what),
    )


def quality_from_json(doc: Any, what: str) -> tuple[float, dict[str, int]]:
    """A label quality's checked ``(labelled_share, flags)``."""
    fields = _mapping(doc, _QUALITY_KEYS, what)
    share = float_field(fields, "labelled_share", what)
    if not 0.0 <= share <= 1.0:
        raise FedRecordError(f"{what}: field 'labelled_share' must be in [0, 1], got {share}")
    flags = fields.get("flags", {})
    if not isinstance(flags, Mapping) or len(flags) > MAX_QUALITY_FLAGS:
        raise FedRecordError(
            f"{what}: field 'flags' must be an object of at most {MAX_QUALITY_FLAGS} counts"
        )
    counts = {
        id_field({"flag": name}, "flag", "flag name", what): int_field(flags, name, 0, what)
        for name in flags
    }
    return share, counts


def parse_shards(value: Any, what: str) -> tuple[ShardUse, ...]:
    """The ``shards`` field: 1 to :data:`MAX_UPDATE_SHARDS` entries, log ids unique."""
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_UPDATE_SHARDS:
        raise FedRecordError(
            f"{what}: field 'shards' must be a list of 1 to {MAX_UPDATE_SHARDS} shards"
        )
    return tuple(
        ShardUse(*shard_from_json(doc, f"{what}: shards[{i}]")) for i, doc in enumerate(value)
    )


def parse_quality(value: Any, what: str) -> LabelQuality:
    """The ``label_quality`` field."""
    share, flags = quality_from_json(value, f"{what}: label_quality")
    return LabelQuality(share, flags)


def check_provenance(
    n_pairs: int,
    shards: Sequence[ShardUse] | None,
    quality: LabelQuality | None,
    what: str,
) -> None:
    """The rules tying the shards and label quality to ``n_pairs``.

    Raises:
        FedRecordError: more than :data:`MAX_UPDATE_SHARDS` shards (or none), a log id twice,
            pairs that do not sum to ``n_pairs``, a flag count above ``n_pairs``.
    """
    if shards is not None:
        if not 1 <= len(shards) <= MAX_UPDATE_SHARDS:
            raise FedRecordError(f"{what}: 1 to {MAX_UPDATE_SHARDS} shards, got {len(shards)}")
        logs = [s.log_id for s in shards]
        if len(set(logs)) != len(logs):
            twice = sorted({log for log in logs if logs.count(log) > 1})
            raise FedRecordError(f"{what}: shards name log ids more than once: {twice[:4]}")
        total = sum(s.pairs for s in shards)
        if total != n_pairs:
            raise FedRecordError(
                f"{what}: the shards' pairs sum to {total}, not the n_pairs {n_pairs} claimed"
            )
    if quality is not None:
        over = sorted(name for name, count in quality.flags.items() if count > n_pairs)
        if over:
            raise FedRecordError(f"{what}: flag counts above n_pairs {n_pairs}: {over[:4]}")
