"""The update request's attachment fields and the ingest reply: round trips and bad input."""

from __future__ import annotations

from typing import Any

import pytest

from shared.federated import FedRecordError, FedUpdateHeader, FedUpdateReply

HEADER = FedUpdateHeader("r-1", "ab" * 32, 1000, 32, 1.5, 0.75)
REPLY = FedUpdateReply("r-1", "veh-1", "ab" * 32, "fed/r-1/veh-1.safetensors", False, 0.25)


def test_header_and_reply_round_trip() -> None:
    assert FedUpdateHeader.from_fields(HEADER.to_fields()) == HEADER
    assert FedUpdateReply.from_json(REPLY.to_json()) == REPLY
    assert REPLY.to_json()["v"] == 1
    # Integer losses are read as floats.
    header = FedUpdateHeader.from_fields({**HEADER.to_fields(), "loss_before": 2})
    assert header.loss_before == 2.0


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"round": None}, "'round'"),
        ({"round": "a/b"}, "'round'"),
        ({"sha256": "xyz"}, "'sha256'"),
        ({"size": 0}, "'size'"),
        ({"size": True}, "'size'"),
        ({"n_pairs": 0}, "'n_pairs'"),
        ({"n_pairs": 2.0}, "'n_pairs'"),
        ({"loss_before": float("nan")}, "'loss_before'"),
        ({"loss_after": "0.1"}, "'loss_after'"),
        ({"loss_after": None}, "'loss_after'"),
    ],
)
def test_malformed_header_fields_are_refused(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(FedRecordError, match=match):
        FedUpdateHeader.from_fields({**HEADER.to_fields(), **changes})


@pytest.mark.parametrize(
    "doc",
    [
        None,
        [],
        {**REPLY.to_json(), "v": 2},
        {**REPLY.to_json(), "duplicate": "no"},
        {**REPLY.to_json(), "vehicle": "*"},
        {**REPLY.to_json(), "delta_norm": None},
        {**REPLY.to_json(), "object_key": 3},
    ],
)
def test_malformed_replies_are_refused(doc: Any) -> None:
    with pytest.raises(FedRecordError):
        FedUpdateReply.from_json(doc)
