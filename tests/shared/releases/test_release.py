"""Release records and offers: signing round trip, tampering of any field, the binding to one
manifest, freshness (replay, downgrade, conflict, expiry) and malformed input."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest

from shared.errors import InvalidInputError, RefusedError
from shared.protocol import generate_keypair
from shared.releases import (
    ModelManifest,
    ModelOffer,
    ModelRelease,
    ReleaseError,
    StaleReleaseError,
    TrustedKeys,
    WeightsInfo,
    check_fresh,
    manifest_digest,
    parse_stamp,
    sign_manifest,
    sign_release,
    verify_offer,
    verify_release,
)
from shared.releases.release import release_message

NAME = "radar-flow"
KEYS = generate_keypair()
TRUSTED = TrustedKeys([KEYS[1]])
T0 = 1_800_000_000.0


def manifest(version: str = "v1", fill: str = "a") -> ModelManifest:
    return sign_manifest(
        ModelManifest(NAME, version, WeightsInfo(fill * 64, 100), {"hidden": 8},
                      created_at="2026-12-13T13:00:00Z"),
        KEYS[0],
    )  # fmt: skip


def release(seq: int = 1, of: ModelManifest | None = None, expires: str = "") -> ModelRelease:
    of = of or manifest()
    return sign_release(
        ModelRelease(NAME, of.version, seq, manifest_digest(of), "2026-12-13T13:00:00Z", expires),
        KEYS[0],
    )


def test_a_signed_release_verifies_and_round_trips_through_json() -> None:
    signed = release(3)
    verify_release(signed, TRUSTED)
    assert ModelRelease.from_json(signed.to_json()) == signed
    offer = ModelOffer(signed, manifest())
    assert ModelOffer.from_json(offer.to_json()) == offer
    verify_offer(ModelOffer.from_json(offer.to_json()), TRUSTED)


@pytest.mark.parametrize(
    ("field", "value"),
    [("sequence", 99), ("version", "v0"), ("manifest_sha256", "b" * 64),
     ("expires_at", "2030-01-01T00:00:00Z"), ("issued_at", "2027-01-01T00:00:00Z"),
     ("name", "other-model")],
)  # fmt: skip
def test_any_change_of_a_signed_release_is_detected(field: str, value: Any) -> None:
    tampered = dataclasses.replace(release(3), **{field: value})
    with pytest.raises(RefusedError, match="does not verify"):
        verify_release(tampered, TRUSTED)


def test_unsigned_untrusted_and_cross_domain_signatures_are_refused() -> None:
    with pytest.raises(RefusedError, match="not signed"):
        verify_release(dataclasses.replace(release(), signature=""), TRUSTED)
    stranger = sign_release(release(), generate_keypair()[0])
    with pytest.raises(RefusedError, match="not trusted"):
        verify_release(stranger, TRUSTED)
    with pytest.raises(RefusedError, match="does not verify"):
        verify_release(dataclasses.replace(release(), signature="!!"), TRUSTED)
    # A manifest's signature never passes for a release's: the domains differ.
    assert release_message(release()).startswith(b"visc-model-release\n")
    borrowed = dataclasses.replace(release(), signature=manifest().signature)
    with pytest.raises(RefusedError):
        verify_release(borrowed, TRUSTED)


def test_an_offer_whose_manifest_is_not_the_one_released_is_refused() -> None:
    v1, v2 = manifest("v1", "a"), manifest("v2", "c")
    with pytest.raises(RefusedError, match="not the manifest served"):
        verify_offer(ModelOffer(release(5, of=v2), v1), TRUSTED)  # an old manifest, new record
    # Same version name, other weights (a re-signed or altered manifest): the sha256 differs.
    other = manifest("v2", "d")
    with pytest.raises(RefusedError, match="not the manifest served"):
        verify_offer(ModelOffer(release(5, of=v2), other), TRUSTED)


def test_freshness_refuses_replays_downgrades_conflicts_and_expired_records() -> None:
    v1, v2 = manifest("v1", "a"), manifest("v2", "c")
    accepted = release(4, of=v2)
    check_fresh(accepted, None, T0)
    check_fresh(accepted, accepted, T0)  # the same record again: fine
    check_fresh(release(5, of=v1), accepted, T0)  # a rollback is a newer record
    with pytest.raises(StaleReleaseError, match="replayed or downgraded"):
        check_fresh(release(3, of=v1), accepted, T0)
    with pytest.raises(StaleReleaseError, match="accepted already for v2"):
        check_fresh(release(4, of=v1), accepted, T0)
    expiring = release(6, expires="2026-12-14T13:00:00Z")
    check_fresh(expiring, accepted, parse_stamp("2026-12-14T12:59:59Z", "t"))
    with pytest.raises(StaleReleaseError, match="expired at 2026-12-14T13:00:00Z"):
        check_fresh(expiring, accepted, parse_stamp("2026-12-14T13:00:00Z", "t"))
    assert issubclass(StaleReleaseError, RefusedError)


@pytest.mark.parametrize(
    "change",
    [{"sequence": 0}, {"sequence": -1}, {"sequence": True}, {"sequence": "1"},
     {"issued_at": "yesterday"}, {"expires_at": "2026-12-13T12:00:00Z"},
     {"manifest_sha256": "zz"}, {"kind": "visc-model-manifest"}, {"schema_version": 2},
     {"extra": 1}],
)  # fmt: skip
def test_malformed_release_records_are_input_errors(change: dict[str, Any]) -> None:
    doc = {**release().to_dict(), **change}
    with pytest.raises(InvalidInputError):
        ModelRelease.from_dict(doc)
    assert issubclass(ReleaseError, InvalidInputError)


def test_a_bare_manifest_or_broken_offer_is_not_an_offer() -> None:
    with pytest.raises(ReleaseError, match="older than release records"):
        ModelOffer.from_json(manifest().to_json())
    with pytest.raises(ReleaseError, match="not valid JSON"):
        ModelOffer.from_json(b"{")
    doc = json.loads(ModelOffer(release(), manifest()).to_json())
    doc["release"]["sequence"] = "x"
    with pytest.raises(InvalidInputError):
        ModelOffer.from_json(json.dumps(doc).encode())


@pytest.mark.parametrize(
    ("data", "why"),
    [(b"[" * 100_000 + b"]" * 100_000, "nested deeper than"),
     (b'{"a":' * 50_000 + b"1" + b"}" * 50_000, "nested deeper than"),
     (b"[" * 40 + b"]" * 40, "nested deeper than"),
     (b'"' + b"x" * (2 << 20) + b'"', "over the limit of")],
    ids=["arrays-100k", "objects-50k", "arrays-40", "oversize"],
)  # fmt: skip
def test_deep_or_oversize_records_are_input_errors_not_crashes(data: bytes, why: str) -> None:
    for parse in (ModelOffer.from_json, ModelRelease.from_json, ModelManifest.from_json):
        with pytest.raises(InvalidInputError, match=why):  # RecursionError before
            parse(data)


def test_a_record_below_the_provisioned_minimum_is_refused_even_with_nothing_accepted() -> None:
    check_fresh(release(4), None, T0, minimum=4)
    with pytest.raises(StaleReleaseError, match="below the minimum release 5"):
        check_fresh(release(4), None, T0, minimum=5)
    with pytest.raises(StaleReleaseError, match="below the minimum release 9"):
        check_fresh(release(8), release(7), T0, minimum=9)
