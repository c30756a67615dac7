"""Round specs: signing round trip, tampering, the closing time, and malformed specs refused."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest

from shared.errors import InvalidInputError, RefusedError
from shared.federated import (
    RoundClosedError,
    RoundSignatureError,
    RoundSpec,
    RoundSpecError,
    check_open,
    sign_round,
    verify_round,
)
from shared.federated.round import round_message
from shared.protocol import generate_keypair
from shared.releases import TrustedKeys, parse_stamp, sign_release
from shared.releases.release import ModelRelease, release_message

KEYS = generate_keypair()
TRUSTED = TrustedKeys([KEYS[1]])


def spec(**changes: Any) -> RoundSpec:
    fields: dict[str, Any] = {
        "round_id": "r-1",
        "model_name": "radar-flow",
        "base_version": "v3",
        "base_sha256": "ab" * 32,
        "created_at": "2026-12-13T15:00:00Z",
        "closes_at": "2026-12-13T15:10:00Z",
        "local_steps": 50,
        "learning_rate": 1e-4,
        "batch_pairs": 4,
        "min_pairs": 16,
        "max_delta_norm": 5.0,
    }
    return RoundSpec(**{**fields, **changes})


def test_a_signed_spec_verifies_and_round_trips_through_json() -> None:
    signed = sign_round(spec(), KEYS[0])
    assert signed.signed
    assert signed.key_id == TRUSTED.ids()[0]
    verify_round(signed, TRUSTED)
    for form in (signed.to_json(), signed.to_json().decode(), json.loads(signed.to_json())):
        back = RoundSpec.from_json(form)
        assert back == signed
        verify_round(back, TRUSTED)
    assert json.loads(signed.to_json())["kind"] == "visc-fed-round"


def test_the_pair_cap_is_signed_and_defaults_to_the_edges_default() -> None:
    assert spec().max_pairs == 256
    signed = sign_round(spec(max_pairs=16), KEYS[0])
    doc = json.loads(signed.to_json())
    assert doc["max_pairs"] == 16
    assert RoundSpec.from_json(signed.to_json()).max_pairs == 16
    doc["max_pairs"] = 4096  # a vehicle or relay raising the cap breaks the signature
    with pytest.raises(RoundSignatureError, match="does not verify"):
        verify_round(RoundSpec.from_json(json.dumps(doc)), TRUSTED)


def test_integer_rates_are_kept_as_floats_so_the_signature_survives_json() -> None:
    signed = sign_round(spec(learning_rate=1, max_delta_norm=3), KEYS[0])
    back = RoundSpec.from_json(signed.to_json())
    assert isinstance(back.learning_rate, float)
    assert isinstance(back.max_delta_norm, float)
    verify_round(back, TRUSTED)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("round_id", "r-2"),
        ("base_version", "v4"),
        ("base_sha256", "cd" * 32),
        ("closes_at", "2026-12-13T16:10:00Z"),
        ("local_steps", 51),
        ("learning_rate", 1e-3),
        ("min_pairs", 1),
        ("max_pairs", 100_000),
        ("max_delta_norm", 500.0),
    ],
)
def test_any_altered_field_breaks_the_signature(field: str, value: Any) -> None:
    altered = dataclasses.replace(sign_round(spec(), KEYS[0]), **{field: value})
    with pytest.raises(RoundSignatureError, match="does not verify"):
        verify_round(altered, TRUSTED)


def test_unsigned_and_untrusted_specs_are_refused() -> None:
    with pytest.raises(RoundSignatureError, match="not signed"):
        verify_round(spec(), TRUSTED)
    other = sign_round(spec(), generate_keypair()[0])
    with pytest.raises(RoundSignatureError, match="not trusted"):
        verify_round(other, TRUSTED)
    assert issubclass(RoundSignatureError, RefusedError)


def test_a_release_signature_cannot_pass_for_a_round_signature() -> None:
    release = sign_release(
        ModelRelease("radar-flow", "v3", 1, "ab" * 32, "2026-12-13T15:00:00Z"), KEYS[0]
    )
    assert round_message(sign_round(spec(), KEYS[0])) != release_message(release)
    forged = dataclasses.replace(spec(), key_id=release.signer, signature=release.signature)
    with pytest.raises(RoundSignatureError):
        verify_round(forged, TRUSTED)


def test_check_open_refuses_at_and_after_closes_at() -> None:
    s = spec()
    closes = parse_stamp(s.closes_at, "closes_at")
    assert s.closes_at_s == closes
    assert s.created_at_s == closes - 600
    check_open(s, closes - 1)
    for now in (closes, closes + 3600):
        with pytest.raises(RoundClosedError, match="closed at 2026-12-13T15:10:00Z"):
            check_open(s, now)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"round_id": "a/b"}, "round id"),
        ({"round_id": "chunk"}, "chunk"),
        ({"model_name": "*"}, "model"),
        ({"base_version": ""}, "version"),
        ({"base_sha256": "xyz"}, "sha256"),
        ({"created_at": "yesterday"}, "created_at"),
        ({"closes_at": "2026-12-13T15:00:00Z"}, "not after"),
        ({"local_steps": 0}, "local_steps"),
        ({"local_steps": 100_001}, "local_steps"),
        ({"local_steps": True}, "local_steps"),
        ({"local_steps": 5.0}, "local_steps"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"learning_rate": 1.5}, "learning_rate"),
        ({"learning_rate": float("nan")}, "learning_rate"),
        ({"learning_rate": "0.1"}, "learning_rate"),
        ({"batch_pairs": 0}, "batch_pairs"),
        ({"min_pairs": -1}, "min_pairs"),
        ({"max_pairs": 15}, "max_pairs"),
        ({"max_pairs": 0}, "max_pairs"),
        ({"max_pairs": 1.5}, "max_pairs"),
        ({"max_pairs": True}, "max_pairs"),
        ({"max_delta_norm": 0.0}, "max_delta_norm"),
        ({"max_delta_norm": float("inf")}, "max_delta_norm"),
    ],
)
def test_malformed_specs_are_refused(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(RoundSpecError, match=match):
        spec(**changes)
    assert issubclass(RoundSpecError, InvalidInputError)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.pop("min_pairs"),
        lambda d: d.pop("max_pairs"),
        lambda d: d.update(max_pairs="256"),
        lambda d: d.update(extra=1),
        lambda d: d.update(kind="visc-model-release"),
        lambda d: d.update(schema_version=2),
        lambda d: d.update(key_id=7),
        lambda d: d.update(local_steps="50"),
    ],
)
def test_malformed_json_documents_are_refused(mutate: Any) -> None:
    doc = json.loads(sign_round(spec(), KEYS[0]).to_json())
    mutate(doc)
    with pytest.raises(RoundSpecError):
        RoundSpec.from_json(json.dumps(doc).encode())


@pytest.mark.parametrize("data", [b"", b"not json", b"[1, 2]", b"\xff\xfe", b"null"])
def test_non_json_and_non_objects_are_refused(data: bytes) -> None:
    with pytest.raises(RoundSpecError):
        RoundSpec.from_json(data)
