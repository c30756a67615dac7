"""The federated update request's attachment fields and the ingest service's reply.

A vehicle sends its weights (safetensors bytes, the whole state dict) as the payload of one
signed query to ``visc/v1/ingest/{vehicle}/fed/{round}/update``
(:func:`shared.transport.keys.fed_update_key`). The attachment holds the auth fields of
:mod:`shared.protocol.signing` plus :class:`FedUpdateHeader`'s fields (``round``, ``sha256``,
``size``, ``n_pairs``, ``loss_before``, ``loss_after``), all covered by the signature. The reply
is :class:`FedUpdateReply`; a refusal is an rpc error reply with the message.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from shared.errors import InvalidInputError
from shared.federated.errors import FedRecordError
from shared.ids import validate_sha256
from shared.transport.keys import check_round_id, checked_id

FED_REPLY_VERSION: Final = 1


def _int(fields: Mapping[str, Any], name: str, minimum: int, what: str) -> int:
    value = fields.get(name)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise FedRecordError(f"{what}: field {name!r} must be an integer >= {minimum}")
    return value


def _float(fields: Mapping[str, Any], name: str, what: str) -> float:
    value = fields.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FedRecordError(f"{what}: field {name!r} must be a finite number")
    return float(value)


def _str(fields: Mapping[str, Any], name: str, what: str) -> str:
    value = fields.get(name)
    if not isinstance(value, str):
        raise FedRecordError(f"{what}: field {name!r} must be a string")
    return value


def _sha(fields: Mapping[str, Any], name: str, what: str) -> str:
    try:
        return validate_sha256(_str(fields, name, what))
    except InvalidInputError as err:
        raise FedRecordError(f"{what}: field {name!r}: {err}") from err


def _round(fields: Mapping[str, Any], what: str) -> str:
    try:
        return check_round_id(_str(fields, "round", what))
    except InvalidInputError as err:
        raise FedRecordError(f"{what}: field 'round': {err}") from err


@dataclass(frozen=True)
class FedUpdateHeader:
    """The attachment fields of an update request, beside the auth fields."""

    round: str
    sha256: str
    size: int
    n_pairs: int
    loss_before: float
    loss_after: float

    def to_fields(self) -> dict[str, Any]:
        return {
            "round": self.round,
            "sha256": self.sha256,
            "size": self.size,
            "n_pairs": self.n_pairs,
            "loss_before": self.loss_before,
            "loss_after": self.loss_after,
        }

    @classmethod
    def from_fields(
        cls, fields: Mapping[str, Any], what: str = "federated update request"
    ) -> FedUpdateHeader:
        return cls(
            round=_round(fields, what),
            sha256=_sha(fields, "sha256", what),
            size=_int(fields, "size", 1, what),
            n_pairs=_int(fields, "n_pairs", 1, what),
            loss_before=_float(fields, "loss_before", what),
            loss_after=_float(fields, "loss_after", what),
        )


@dataclass(frozen=True)
class FedUpdateReply:
    """Ingest's answer to an accepted update; ``duplicate`` when it held this one already."""

    round: str
    vehicle: str
    sha256: str
    object_key: str
    duplicate: bool
    delta_norm: float
    v: int = FED_REPLY_VERSION

    def to_json(self) -> dict[str, Any]:
        return {
            "v": self.v,
            "round": self.round,
            "vehicle": self.vehicle,
            "sha256": self.sha256,
            "object_key": self.object_key,
            "duplicate": self.duplicate,
            "delta_norm": self.delta_norm,
        }

    @classmethod
    def from_json(cls, doc: Any, what: str = "federated update reply") -> FedUpdateReply:
        if not isinstance(doc, Mapping):
            raise FedRecordError(f"{what}: expected a JSON object, got {type(doc).__name__}")
        if doc.get("v") != FED_REPLY_VERSION:
            raise FedRecordError(f"{what}: version {doc.get('v')!r} is not supported")
        duplicate = doc.get("duplicate")
        if not isinstance(duplicate, bool):
            raise FedRecordError(f"{what}: field 'duplicate' must be true or false")
        vehicle = _str(doc, "vehicle", what)
        try:
            checked_id(vehicle, "vehicle id")
        except InvalidInputError as err:
            raise FedRecordError(f"{what}: field 'vehicle': {err}") from err
        return cls(
            round=_round(doc, what),
            vehicle=vehicle,
            sha256=_sha(doc, "sha256", what),
            object_key=_str(doc, "object_key", what),
            duplicate=duplicate,
            delta_norm=_float(doc, "delta_norm", what),
        )
