"""The VISC Zenoh key space (DESIGN §3), built and parsed in one place.

Every id that becomes a key chunk is checked by :func:`shared.ids.validate_id`, which rules out
``/``, ``..``, the Zenoh wildcards ``*`` and ``$*``, ``?``, ``#`` and whitespace, so a key built
here always names exactly one resource and one vehicle cannot write into another's space.

=====================================================  ============================================
key                                                    use
=====================================================  ============================================
``visc/v1/ingest/{vehicle}/{log}/chunk/{index}``       upload one chunk of a log (queryable, acked)
``visc/v1/ingest/{vehicle}/{log}/commit``              finish an upload (queryable)
``visc/v1/ingest/{vehicle}/{log}/status``              what the ingest service has (queryable)
``visc/v1/ingest/{vehicle}/fed/{round}/update``        a vehicle's weights for a federated round
``visc/v1/fed/{model}/round``                          the open round's signed spec (queryable)
``visc/v1/models/{name}/manifest``                     latest promoted model (published, queryable)
``visc/v1/models/{name}/{version}/blob/{index}``       chunks of a model artifact (queryable)
``visc/v1/fleet/{vehicle}/...``                        liveliness, telemetry, inference output
=====================================================  ============================================
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Final, Literal

from shared.errors import InvalidInputError
from shared.ids import ID_PATTERN, InvalidIdError, validate_id
from shared.transport.errors import KeySpaceError

KEY_PREFIX: Final = "visc/v1"
INGEST_PREFIX: Final = f"{KEY_PREFIX}/ingest"
MODELS_PREFIX: Final = f"{KEY_PREFIX}/models"
FLEET_PREFIX: Final = f"{KEY_PREFIX}/fleet"
FED_PREFIX: Final = f"{KEY_PREFIX}/fed"

#: Largest chunk or blob index a key may carry (indexes are decimal, no sign, no leading zeros).
MAX_INDEX: Final = 10**9 - 1

IngestKind = Literal["chunk", "commit", "status", "fed_update"]

#: Selectors for the ingest service's queryables: one per kind, any vehicle, any log.
INGEST_CHUNK_SELECTOR: Final = f"{INGEST_PREFIX}/*/*/chunk/*"
INGEST_COMMIT_SELECTOR: Final = f"{INGEST_PREFIX}/*/*/commit"
INGEST_STATUS_SELECTOR: Final = f"{INGEST_PREFIX}/*/*/status"
#: Federated updates: any vehicle, any round (the log slot of the key carries ``fed``).
INGEST_FED_SELECTOR: Final = f"{INGEST_PREFIX}/*/fed/*/update"
INGEST_SELECTOR: Final = f"{INGEST_PREFIX}/**"
#: Every model's round spec queryable (for the production router ACL and tools).
FED_ROUND_SELECTOR: Final = f"{FED_PREFIX}/*/round"
#: Every manifest, every model (for the edge's subscriber).
MODEL_MANIFEST_SELECTOR: Final = f"{MODELS_PREFIX}/*/manifest"
#: Every blob chunk of every model version (for the model server).
MODEL_BLOB_SELECTOR: Final = f"{MODELS_PREFIX}/*/*/blob/*"
#: Everything every vehicle publishes under ``visc/v1/fleet``.
FLEET_SELECTOR: Final = f"{FLEET_PREFIX}/**"


@dataclass(frozen=True)
class IngestKey:
    """A parsed ingest key; ``index`` is set for chunks only. Unpacks as a 4-tuple.

    For a ``fed_update`` key, ``log`` holds the round id.
    """

    vehicle: str
    log: str
    kind: IngestKind
    index: int | None

    def __iter__(self) -> Iterator[str | int | None]:
        return iter((self.vehicle, self.log, self.kind, self.index))


def checked_id(value: str, kind: str = "id") -> str:
    """:func:`shared.ids.validate_id`, also refusing a final newline (which it lets through)."""
    validate_id(value, kind)
    # validate_id's pattern ends in "$", which also matches before a final newline.
    if not ID_PATTERN.fullmatch(value):
        raise InvalidIdError(f"invalid {kind} {value!r}: ids cannot contain a newline")
    return value


def _vehicle(value: str) -> str:
    return checked_id(value, "vehicle id")


def _log(value: str) -> str:
    return checked_id(value, "log id")


def _model(value: str) -> str:
    return checked_id(value, "model name")


def _version(value: str) -> str:
    return checked_id(value, "model version")


def check_round_id(value: str) -> str:
    """A round id that may become a key chunk; ``chunk`` is refused (it would read as a chunk)."""
    checked_id(value, "round id")
    if value == "chunk":
        raise KeySpaceError("invalid round id 'chunk': the update key would read as a chunk key")
    return value


_round = check_round_id


def _index(value: int, what: str = "chunk index") -> str:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_INDEX:
        raise KeySpaceError(f"invalid {what} {value!r}: expected an integer in 0..{MAX_INDEX}")
    return str(value)


def _parse_index(text: str, key: str) -> int:
    if not text.isascii() or not text.isdigit() or (len(text) > 1 and text[0] == "0"):
        raise KeySpaceError(f"invalid key {key!r}: index {text!r} is not a decimal integer")
    value = int(text)
    if value > MAX_INDEX:
        raise KeySpaceError(f"invalid key {key!r}: index {value} is above {MAX_INDEX}")
    return value


def ingest_log_prefix(vehicle: str, log: str) -> str:
    """``visc/v1/ingest/{vehicle}/{log}``."""
    return f"{INGEST_PREFIX}/{_vehicle(vehicle)}/{_log(log)}"


def ingest_chunk_key(vehicle: str, log: str, index: int) -> str:
    """``visc/v1/ingest/{vehicle}/{log}/chunk/{index}``."""
    return f"{ingest_log_prefix(vehicle, log)}/chunk/{_index(index)}"


def ingest_commit_key(vehicle: str, log: str) -> str:
    """``visc/v1/ingest/{vehicle}/{log}/commit``."""
    return f"{ingest_log_prefix(vehicle, log)}/commit"


def ingest_status_key(vehicle: str, log: str) -> str:
    """``visc/v1/ingest/{vehicle}/{log}/status``."""
    return f"{ingest_log_prefix(vehicle, log)}/status"


def fed_update_key(vehicle: str, round_id: str) -> str:
    """``visc/v1/ingest/{vehicle}/fed/{round_id}/update``."""
    return f"{INGEST_PREFIX}/{_vehicle(vehicle)}/fed/{_round(round_id)}/update"


def fed_round_key(model: str) -> str:
    """``visc/v1/fed/{model}/round``."""
    return f"{FED_PREFIX}/{_model(model)}/round"


def parse_ingest_key(key: str) -> IngestKey:
    """Split an ingest key into vehicle, log, kind and chunk index, or raise KeySpaceError.

    A federated update key parses as ``IngestKey(vehicle, round_id, "fed_update", None)``.
    """
    if not isinstance(key, str):
        raise KeySpaceError(f"invalid ingest key {key!r}: not a string")
    prefix = INGEST_PREFIX + "/"
    if not key.startswith(prefix):
        raise KeySpaceError(f"invalid ingest key {key!r}: does not start with {prefix!r}")
    parts = key[len(prefix) :].split("/")
    try:
        if len(parts) == 4 and parts[1] == "fed" and parts[3] == "update":
            return IngestKey(_vehicle(parts[0]), _round(parts[2]), "fed_update", None)
        if len(parts) == 4 and parts[2] == "chunk":
            vehicle, log = _vehicle(parts[0]), _log(parts[1])
            return IngestKey(vehicle, log, "chunk", _parse_index(parts[3], key))
        if len(parts) == 3 and parts[2] in ("commit", "status"):
            kind: IngestKind = "commit" if parts[2] == "commit" else "status"
            return IngestKey(_vehicle(parts[0]), _log(parts[1]), kind, None)
    except KeySpaceError:
        raise
    except InvalidInputError as err:
        raise KeySpaceError(f"invalid ingest key {key!r}: {err}") from err
    raise KeySpaceError(
        f"invalid ingest key {key!r}: expected {prefix}VEHICLE/LOG/chunk/INDEX, "
        f"{prefix}VEHICLE/LOG/commit, {prefix}VEHICLE/LOG/status or "
        f"{prefix}VEHICLE/fed/ROUND/update"
    )


def model_manifest_key(name: str) -> str:
    """``visc/v1/models/{name}/manifest``."""
    return f"{MODELS_PREFIX}/{_model(name)}/manifest"


def model_blob_key(name: str, version: str, index: int) -> str:
    """``visc/v1/models/{name}/{version}/blob/{index}``."""
    return f"{MODELS_PREFIX}/{_model(name)}/{_version(version)}/blob/{_index(index, 'blob index')}"


def model_blob_selector(name: str, version: str) -> str:
    """Every blob chunk of one model version: ``visc/v1/models/{name}/{version}/blob/*``."""
    return f"{MODELS_PREFIX}/{_model(name)}/{_version(version)}/blob/*"


@dataclass(frozen=True)
class ModelKey:
    """A parsed model key: a manifest (``version`` and ``index`` None) or one blob chunk."""

    name: str
    kind: Literal["manifest", "blob"]
    version: str | None = None
    index: int | None = None


def parse_model_key(key: str) -> ModelKey:
    """Split a manifest or blob key into its parts, or raise KeySpaceError."""
    prefix = MODELS_PREFIX + "/"
    if not isinstance(key, str) or not key.startswith(prefix):
        raise KeySpaceError(f"invalid model key {key!r}: does not start with {prefix!r}")
    parts = key[len(prefix) :].split("/")
    try:
        if len(parts) == 2 and parts[1] == "manifest":
            return ModelKey(_model(parts[0]), "manifest")
        if len(parts) == 4 and parts[2] == "blob":
            version = _version(parts[1])
            return ModelKey(_model(parts[0]), "blob", version, _parse_index(parts[3], key))
    except KeySpaceError:
        raise
    except InvalidInputError as err:
        raise KeySpaceError(f"invalid model key {key!r}: {err}") from err
    raise KeySpaceError(
        f"invalid model key {key!r}: expected {prefix}NAME/manifest or "
        f"{prefix}NAME/VERSION/blob/INDEX"
    )


def fleet_key(vehicle: str, *parts: str) -> str:
    """``visc/v1/fleet/{vehicle}/{part}/...``; each part is validated like an id.

    E.g. ``fleet_key(v, "alive")`` for the liveliness token, ``fleet_key(v, "telemetry")``,
    ``fleet_key(v, "inference", model)``.
    """
    checked = [checked_id(part, "fleet key part") for part in parts]
    return "/".join([FLEET_PREFIX, _vehicle(vehicle), *checked])


def fleet_selector(*parts: str) -> str:
    """The same ``parts`` for every vehicle: ``visc/v1/fleet/*/{part}/...``."""
    checked = [checked_id(part, "fleet key part") for part in parts]
    return "/".join([FLEET_PREFIX, "*", *checked])
