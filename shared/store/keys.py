"""Object keys: the one validator, and builders for the layout of DESIGN.md section 3.

A key is a relative, ``/``-separated path of 1 to :data:`MAX_KEY_LENGTH` characters. Each segment
is 1 to :data:`MAX_SEGMENT_LENGTH` characters from letters, digits, ``.``, ``_`` and ``-``, and
does not start with ``.``. That rules out ``..`` and ``.`` segments, hidden names (the file
backend keeps its temporary and metadata files under names starting with ``.``, so they can never
collide with a key), absolute paths, backslashes, empty segments and non-ASCII text. The segment
bound leaves room under the usual 255-byte file-name limit for the file backend's suffixes.
"""

from __future__ import annotations

import re
from typing import Final

from shared.ids import log_id, model_name, model_version, validate_id, validate_sha256, vehicle_id
from shared.store.errors import InvalidKeyError

MAX_KEY_LENGTH: Final = 512
MAX_SEGMENT_LENGTH: Final = 200
_SEGMENT: Final = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]*")
_MAX_STAGING_INDEX: Final = 99_999_999
_MAX_OFFSET: Final = 10**15 - 1
_MAX_LENGTH: Final = 10**9 - 1
#: The prefix of every staged upload's objects.
STAGING_ROOT: Final = "staging/"
#: The name of a staged upload's claim object, beside its chunks.
STAGED_CLAIM: Final = "claim.json"


def validate_key(key: str) -> str:
    """Return ``key`` if it is a valid object key, else raise :class:`InvalidKeyError`."""
    if not isinstance(key, str):
        raise InvalidKeyError(f"invalid object key {key!r}: a key is a str")
    if not key:
        raise InvalidKeyError("invalid object key '': a key is not empty")
    if len(key) > MAX_KEY_LENGTH:
        raise InvalidKeyError(
            f"invalid object key {key[:40]!r}...: {len(key)} characters, at most {MAX_KEY_LENGTH}"
        )
    for segment in key.split("/"):
        if len(segment) > MAX_SEGMENT_LENGTH:
            raise InvalidKeyError(
                f"invalid object key {key!r}: a segment has {len(segment)} characters, "
                f"at most {MAX_SEGMENT_LENGTH}"
            )
        if not _SEGMENT.fullmatch(segment):
            raise InvalidKeyError(
                f"invalid object key {key!r}: segment {segment!r} must be non-empty, use only "
                "letters, digits, '.', '_' or '-', and not start with '.' (no leading '/', "
                "no '//', '.', '..' or backslash)"
            )
    return key


def validate_prefix(prefix: str) -> str:
    """Return ``prefix`` if it could begin a valid key ('' and a trailing '/' are allowed)."""
    if prefix == "":
        return prefix
    validate_key(prefix.removesuffix("/"))
    return prefix


def log_key(vehicle: str, log: str) -> str:
    """``logs/{vehicle}/{log}.mcap``: a recorded drive segment."""
    return f"logs/{vehicle_id(vehicle)}/{log_id(log)}.mcap"


def quarantine_key(vehicle: str, log: str) -> str:
    """``quarantine/{vehicle}/{log}.mcap``: a log that failed validation, kept for inspection."""
    return f"quarantine/{vehicle_id(vehicle)}/{log_id(log)}.mcap"


def label_key(labeler_version: str, vehicle: str, log: str) -> str:
    """``labels/{labeler_version}/{vehicle}/{log}.npz``: pseudo-labels of one log."""
    version = validate_id(labeler_version, "labeler version")
    return f"labels/{version}/{vehicle_id(vehicle)}/{log_id(log)}.npz"


def model_key(name: str, version: str) -> str:
    """``models/{name}/{version}/model.safetensors``: a model's weights."""
    return f"models/{model_name(name)}/{model_version(version)}/model.safetensors"


def model_manifest_key(name: str, version: str) -> str:
    """``models/{name}/{version}/manifest.json``: a model's signed manifest."""
    return f"models/{model_name(name)}/{model_version(version)}/manifest.json"


def fed_key(round_id: int | str, vehicle: str) -> str:
    """``fed/{round}/{vehicle}.safetensors``: one vehicle's update in a federated round.

    Args:
        round_id: a round number (a non-negative int) or a round id.
        vehicle: the vehicle id.
    """
    if isinstance(round_id, bool) or not isinstance(round_id, int | str):
        raise InvalidKeyError(f"invalid federated round {round_id!r}: use an int or an id")
    if isinstance(round_id, int):
        if round_id < 0:
            raise InvalidKeyError(f"invalid federated round {round_id}: must be >= 0")
        round_part = str(round_id)
    else:
        round_part = validate_id(round_id, "federated round")
    return f"fed/{round_part}/{vehicle_id(vehicle)}.safetensors"


def staging_prefix(vehicle: str, log: str) -> str:
    """``staging/{vehicle}/{log}/``: where the chunks of one upload in progress are kept."""
    return f"staging/{vehicle_id(vehicle)}/{log_id(log)}/"


def staging_key(vehicle: str, log: str, index: int) -> str:
    """``staging/{vehicle}/{log}/{index:08d}.chunk``: one chunk; keys sort in chunk order."""
    valid = isinstance(index, int) and not isinstance(index, bool)
    if not valid or not 0 <= index <= _MAX_STAGING_INDEX:
        raise InvalidKeyError(
            f"invalid chunk index {index!r} for log {log!r}: an int in 0..{_MAX_STAGING_INDEX}"
        )
    return f"{staging_prefix(vehicle, log)}{index:08d}.chunk"


def staged_upload_prefix(vehicle: str, log: str, log_sha256: str) -> str:
    """``staging/{vehicle}/{log}/{log_sha256}/``: one upload's chunks kept in the store itself
    (ingest replicas: any of them can take any chunk); see :func:`staged_chunk_key`."""
    return f"{staging_prefix(vehicle, log)}{validate_sha256(log_sha256)}/"


def staged_chunk_key(vehicle: str, log: str, log_sha256: str, offset: int, length: int) -> str:
    """``staging/{vehicle}/{log}/{log_sha256}/{offset:015d}-{length:09d}.chunk``: the bytes of
    one chunk of an upload, by range (keys sort in offset order)."""
    for name, value, most in (("offset", offset, _MAX_OFFSET), ("length", length, _MAX_LENGTH)):
        if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= most:
            raise InvalidKeyError(
                f"invalid chunk {name} {value!r} for log {log!r}: an int in 0..{most}"
            )
    return f"{staged_upload_prefix(vehicle, log, log_sha256)}{offset:015d}-{length:09d}.chunk"


def staged_claim_key(vehicle: str, log: str, log_sha256: str) -> str:
    """``staging/{vehicle}/{log}/{log_sha256}/claim.json``: what a staged upload claims (its
    log size), written once by its first chunk."""
    return f"{staged_upload_prefix(vehicle, log, log_sha256)}{STAGED_CLAIM}"
