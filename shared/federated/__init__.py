"""Federated rounds: the signed round spec, the update request and reply, update validation.

The trainer signs a :class:`RoundSpec` and serves it while the round is open; vehicles train
locally and send their weights to ingest (:class:`FedUpdateHeader` fields on a signed request);
ingest and the trainer both check each update against the base (:func:`check_update`).
"""

from shared.federated.errors import (
    FederatedError,
    FedRecordError,
    RoundClosedError,
    RoundSignatureError,
    RoundSpecError,
    UpdateRejectedError,
)
from shared.federated.provenance import (
    MAX_QUALITY_FLAGS,
    MAX_UPDATE_SHARDS,
    LabelQuality,
    ShardUse,
)
from shared.federated.records import FED_REPLY_VERSION, FedUpdateHeader, FedUpdateReply
from shared.federated.round import (
    DEFAULT_MAX_PAIRS,
    OBJECTIVES,
    ROUND_KIND,
    ROUND_SCHEMA_VERSION,
    Objective,
    RoundSpec,
    check_open,
    round_message,
    sign_round,
    verify_round,
)
from shared.federated.update import UpdateStats, check_update, dump_update, load_update

__all__ = [
    "DEFAULT_MAX_PAIRS",
    "FED_REPLY_VERSION",
    "MAX_QUALITY_FLAGS",
    "MAX_UPDATE_SHARDS",
    "OBJECTIVES",
    "ROUND_KIND",
    "ROUND_SCHEMA_VERSION",
    "FedRecordError",
    "FedUpdateHeader",
    "FedUpdateReply",
    "FederatedError",
    "LabelQuality",
    "Objective",
    "RoundClosedError",
    "RoundSignatureError",
    "RoundSpec",
    "RoundSpecError",
    "ShardUse",
    "UpdateRejectedError",
    "UpdateStats",
    "check_open",
    "check_update",
    "dump_update",
    "load_update",
    "round_message",
    "sign_round",
    "verify_round",
]
