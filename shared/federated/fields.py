"""Typed reads of the fields of an update request or reply (one untrusted JSON mapping).

Each read names the field and the request (``what``) in its :class:`FedRecordError`, and refuses
what JSON can carry but the field cannot hold (a bool for an int, NaN, a wrong type).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from shared.errors import InvalidInputError
from shared.federated.errors import FedRecordError
from shared.ids import validate_sha256
from shared.transport.keys import check_round_id, checked_id


def int_field(fields: Mapping[str, Any], name: str, minimum: int, what: str) -> int:
    """An integer at least ``minimum``."""
    value = fields.get(name)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise FedRecordError(f"{what}: field {name!r} must be an integer >= {minimum}")
    return value


def float_field(fields: Mapping[str, Any], name: str, what: str) -> float:
    """A finite number, as a float."""
    value = fields.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FedRecordError(f"{what}: field {name!r} must be a finite number")
    return float(value)


def str_field(fields: Mapping[str, Any], name: str, what: str) -> str:
    """A string."""
    value = fields.get(name)
    if not isinstance(value, str):
        raise FedRecordError(f"{what}: field {name!r} must be a string")
    return value


def sha_field(fields: Mapping[str, Any], name: str, what: str) -> str:
    """A sha256 in hex."""
    try:
        return validate_sha256(str_field(fields, name, what))
    except InvalidInputError as err:
        raise FedRecordError(f"{what}: field {name!r}: {err}") from err


def id_field(fields: Mapping[str, Any], name: str, kind: str, what: str) -> str:
    """An id (:func:`shared.transport.keys.checked_id`) of ``kind``."""
    try:
        return checked_id(str_field(fields, name, what), kind)
    except InvalidInputError as err:
        raise FedRecordError(f"{what}: field {name!r}: {err}") from err


def round_field(fields: Mapping[str, Any], what: str) -> str:
    """The ``round`` field: a round id that may become a key chunk."""
    try:
        return check_round_id(str_field(fields, "round", what))
    except InvalidInputError as err:
        raise FedRecordError(f"{what}: field 'round': {err}") from err
