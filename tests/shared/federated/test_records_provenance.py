"""The update request's shards and label quality: optional, bounded, tied to n_pairs, signed."""

from __future__ import annotations

import json
from typing import Any

import pytest

from shared.federated import (
    MAX_QUALITY_FLAGS,
    MAX_UPDATE_SHARDS,
    FedRecordError,
    FedUpdateHeader,
    LabelQuality,
    ShardUse,
)
from shared.protocol import SignatureError, generate_keypair, sign_request, verify_request
from shared.transport.messages import ATTACHMENT_LIMITS, encode_attachment

SHARDS = (ShardUse("log-a", "aa" * 32, 20), ShardUse("log-b", "bb" * 32, 12))
QUALITY = LabelQuality(0.75, {"camera_blind": 3, "no_dynamic": 0, "radar_gap": 1})
HEADER = FedUpdateHeader("r-1", "ab" * 32, 1000, 32, 1.5, 0.75, SHARDS, QUALITY)
OLD = FedUpdateHeader("r-1", "ab" * 32, 1000, 32, 1.5, 0.75)


def test_shards_and_label_quality_round_trip_through_the_wire_form() -> None:
    fields = HEADER.to_fields()
    assert fields["shards"][0] == {"log_id": "log-a", "shard_sha256": "aa" * 32, "pairs": 20}
    assert fields["label_quality"] == {
        "labelled_share": 0.75,
        "flags": {"camera_blind": 3, "no_dynamic": 0, "radar_gap": 1},
    }
    parsed = FedUpdateHeader.from_fields(json.loads(json.dumps(fields)))
    assert parsed == HEADER
    assert parsed.shards == SHARDS


def test_an_old_update_carries_neither_field_and_still_parses() -> None:
    fields = OLD.to_fields()
    assert set(fields) == {"round", "sha256", "size", "n_pairs", "loss_before", "loss_after"}
    parsed = FedUpdateHeader.from_fields(fields)
    assert parsed.shards is None
    assert parsed.label_quality is None
    only_quality = FedUpdateHeader.from_fields({**fields, "label_quality": QUALITY.to_json()})
    assert only_quality.shards is None
    assert only_quality.label_quality == QUALITY


def shard(log: Any = "log-a", sha: Any = "aa" * 32, pairs: Any = 32) -> dict[str, Any]:
    return {"log_id": log, "shard_sha256": sha, "pairs": pairs}


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"shards": [shard(pairs=31)]}, "sum to 31, not the n_pairs 32"),
        ({"shards": [shard(pairs=16), shard(pairs=16)]}, "more than once.*log-a"),
        ({"shards": []}, "list of 1 to"),
        ({"shards": None}, "list of 1 to"),
        ({"shards": {"log-a": 32}}, "list of 1 to"),
        ({"shards": [shard(log="../x")]}, "log_id"),
        ({"shards": [shard(log=7)]}, "log_id"),
        ({"shards": [shard(sha="zz")]}, "shard_sha256"),
        ({"shards": [shard(pairs=0), shard("log-b", pairs=32)]}, "'pairs'.*>= 1"),
        ({"shards": [shard(pairs=True)]}, "'pairs'"),
        ({"shards": [shard(pairs=32.0)]}, "'pairs'"),
        ({"shards": [{**shard(), "extra": 1}]}, "unknown fields"),
        ({"shards": ["log-a"]}, "expected a JSON object"),
        ({"label_quality": {"labelled_share": 1.5, "flags": {}}}, r"\[0, 1\]"),
        ({"label_quality": {"labelled_share": float("nan")}}, "labelled_share"),
        ({"label_quality": {"labelled_share": 0.5, "flags": {"camera_blind": 33}}}, "above"),
        ({"label_quality": {"labelled_share": 0.5, "flags": {"camera_blind": -1}}}, ">= 0"),
        ({"label_quality": {"labelled_share": 0.5, "flags": {"a b": 1}}}, "flag name"),
        ({"label_quality": {"labelled_share": 0.5, "flags": [1]}}, "'flags'"),
        ({"label_quality": {"labelled_share": 0.5, "x": 1}}, "unknown fields"),
        ({"label_quality": 0.5}, "expected a JSON object"),
    ],
)
def test_malformed_provenance_is_refused(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(FedRecordError, match=match):
        FedUpdateHeader.from_fields({**OLD.to_fields(), **changes})


def test_the_bounds_on_shards_and_flags() -> None:
    many = [shard(f"log-{i}", pairs=1) for i in range(MAX_UPDATE_SHARDS + 1)]
    base = {**OLD.to_fields(), "n_pairs": MAX_UPDATE_SHARDS}
    with pytest.raises(FedRecordError, match="list of 1 to 128"):
        FedUpdateHeader.from_fields({**base, "shards": many})
    at_bound = FedUpdateHeader.from_fields({**base, "shards": many[:-1]})
    assert at_bound.shards is not None
    assert len(at_bound.shards) == MAX_UPDATE_SHARDS
    flags = {f"flag-{i}": 0 for i in range(MAX_QUALITY_FLAGS + 1)}
    with pytest.raises(FedRecordError, match="at most 16"):
        LabelQuality(0.5, flags)


def test_a_header_at_the_bounds_fits_in_an_attachment() -> None:
    """The longest ids at the shard bound, signed, stay under the attachment's 64 KiB."""
    shards = tuple(ShardUse(f"{i:03d}" + "x" * 61, "ab" * 32, 10**6) for i in range(128))
    flags = {f"{i:02d}" + "f" * 62: 0 for i in range(MAX_QUALITY_FLAGS)}
    header = FedUpdateHeader(
        "r" * 64, "ab" * 32, 2**40, 128 * 10**6, 1e300, 1e-300, shards, LabelQuality(1.0, flags)
    )
    private, _ = generate_keypair()
    auth = sign_request(private, "k", b"x", vehicle="v" * 64, now_ns=2**62,
                        fields=header.to_fields())  # fmt: skip
    size = len(encode_attachment(auth) or b"")
    assert size < ATTACHMENT_LIMITS.max_bytes


def test_building_a_header_checks_the_same_rules_as_parsing_it() -> None:
    with pytest.raises(FedRecordError, match="sum to 32, not the n_pairs 33"):
        FedUpdateHeader("r-1", "ab" * 32, 1000, 33, 1.5, 0.75, SHARDS)
    with pytest.raises(FedRecordError, match="log_id"):
        ShardUse("bad/id", "aa" * 32, 1)
    with pytest.raises(FedRecordError, match="'pairs'"):
        ShardUse("log-a", "aa" * 32, 0)


def test_the_signature_covers_the_shards() -> None:
    private, public = generate_keypair()
    auth = sign_request(private, "visc/v1/ingest/veh-1/fed/r-1/update", b"w", vehicle="veh-1",
                        now_ns=1, fields=HEADER.to_fields())  # fmt: skip
    verify_request(public, "visc/v1/ingest/veh-1/fed/r-1/update", b"w", auth)
    forged = json.loads(json.dumps(auth))
    forged["shards"][0]["pairs"], forged["shards"][1]["pairs"] = 30, 2  # same sum
    with pytest.raises(SignatureError):
        verify_request(public, "visc/v1/ingest/veh-1/fed/r-1/update", b"w", forged)
