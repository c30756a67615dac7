"""The round's objective and FedProx mu: signed, verified, and absent from specs signed before.

``round_spec_v1.json`` was signed by the round-spec code of before these fields (commit
8ad987b) with the fixed test key ``bytes(range(32))``; it must parse and verify unchanged.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from shared.federated import (
    OBJECTIVES,
    RoundSignatureError,
    RoundSpec,
    RoundSpecError,
    sign_round,
    verify_round,
)
from shared.protocol import generate_keypair
from shared.protocol.signing import public_key_of
from shared.releases import TrustedKeys
from tests.shared.federated.test_round import spec

OLD_SPEC = Path(__file__).with_name("round_spec_v1.json")
OLD_KEY = TrustedKeys([public_key_of(bytes(range(32)))])
KEYS = generate_keypair()
TRUSTED = TrustedKeys([KEYS[1]])


def test_a_spec_signed_before_the_new_fields_still_verifies_with_the_old_behaviour() -> None:
    data = OLD_SPEC.read_bytes().strip()
    old = RoundSpec.from_json(data)
    verify_round(old, OLD_KEY)
    assert (old.objective, old.proximal_mu) == ("self", 0.0)
    assert old.to_json() == data  # read back, the canonical JSON is the one that was signed


def test_defaults_are_left_out_so_an_l_self_round_is_signed_as_before() -> None:
    signed = sign_round(spec(), KEYS[0])
    doc = json.loads(signed.to_json())
    assert "objective" not in doc
    assert "proximal_mu" not in doc
    assert set(OBJECTIVES) == {"self", "visc"}


def test_objective_and_mu_are_signed_and_round_trip() -> None:
    signed = sign_round(spec(objective="visc", proximal_mu=0.01), KEYS[0])
    doc = json.loads(signed.to_json())
    assert (doc["objective"], doc["proximal_mu"]) == ("visc", 0.01)
    back = RoundSpec.from_json(signed.to_json())
    assert back == signed
    verify_round(back, TRUSTED)
    assert isinstance(sign_round(spec(proximal_mu=1), KEYS[0]).proximal_mu, float)


@pytest.mark.parametrize(
    ("field", "value"), [("objective", "self"), ("objective", "visc"), ("proximal_mu", 0.5)]
)
def test_changing_objective_or_mu_breaks_the_signature(field: str, value: Any) -> None:
    signed = sign_round(spec(objective="visc", proximal_mu=0.01), KEYS[0])
    altered = dataclasses.replace(signed, **{field: value})
    if altered == signed:
        altered = dataclasses.replace(signed, objective="self")
    with pytest.raises(RoundSignatureError, match="does not verify"):
        verify_round(altered, TRUSTED)


def test_adding_an_objective_to_an_old_signed_spec_breaks_its_signature() -> None:
    doc = json.loads(OLD_SPEC.read_bytes())
    doc["objective"] = "visc"
    with pytest.raises(RoundSignatureError, match="does not verify"):
        verify_round(RoundSpec.from_json(json.dumps(doc)), OLD_KEY)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"objective": "oracle"}, "objective"),
        ({"objective": 1}, "objective"),
        ({"proximal_mu": -0.1}, "proximal_mu"),
        ({"proximal_mu": float("nan")}, "proximal_mu"),
        ({"proximal_mu": float("inf")}, "proximal_mu"),
        ({"proximal_mu": 2e6}, "proximal_mu"),
        ({"proximal_mu": True}, "proximal_mu"),
        ({"proximal_mu": False}, "proximal_mu"),
        ({"proximal_mu": "0.1"}, "proximal_mu"),
    ],
)
def test_malformed_objective_or_mu_is_refused(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(RoundSpecError, match=match):
        spec(**changes)
