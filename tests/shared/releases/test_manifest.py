"""Signed model manifests: round trip, and every kind of tampering is refused."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest

from shared.errors import InvalidInputError, RefusedError
from shared.ids import sha256_bytes
from shared.protocol import generate_keypair, load_private_key
from shared.releases import (
    ArtifactIntegrityError,
    ManifestError,
    ManifestSignatureError,
    ModelManifest,
    TrustedKeys,
    WeightsInfo,
    check_weights,
    key_id,
    parse_public_key,
    sign_manifest,
    verify_manifest,
    write_signing_key,
)

WEIGHTS = b"\x00safetensors-ish weights\x01" * 10


def manifest(weights: bytes = WEIGHTS, **changes: object) -> ModelManifest:
    fields: dict[str, object] = {
        "name": "radar-flow",
        "version": "v1",
        "weights": WeightsInfo(sha256=sha256_bytes(weights), size=len(weights)),
        "model_config": {"schema_version": 1, "hidden": 32, "encoder_k": [8, 16]},
        "training": {"logs": 3, "pairs": 120},
        "metrics": {"epe_m": 0.25, "miou": 0.5},
        "created_at": "2026-12-13T13:00:00Z",
        **changes,
    }
    return ModelManifest(**fields)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def pair() -> tuple[bytes, bytes]:
    return generate_keypair()


def test_signed_manifest_round_trips_through_json_and_verifies(pair: tuple[bytes, bytes]) -> None:
    signed = sign_manifest(manifest(), pair[0])
    assert signed.signer == key_id(pair[1])
    back = ModelManifest.from_json(signed.to_json())
    assert back == signed
    verify_manifest(back, TrustedKeys([pair[1]]))
    check_weights(back, WEIGHTS)


def test_a_changed_byte_in_the_manifest_breaks_the_signature(pair: tuple[bytes, bytes]) -> None:
    doc = json.loads(sign_manifest(manifest(), pair[0]).to_json())
    doc["metrics"]["epe_m"] = 0.01  # a better score than it earned
    with pytest.raises(ManifestSignatureError, match="does not verify"):
        verify_manifest(ModelManifest.from_dict(doc), TrustedKeys([pair[1]]))


def test_changed_weights_fail_the_integrity_check(
    pair: tuple[bytes, bytes], tmp_path: Path
) -> None:
    signed = sign_manifest(manifest(), pair[0])
    flipped = bytearray(WEIGHTS)
    flipped[5] ^= 1
    with pytest.raises(ArtifactIntegrityError, match="sha256"):
        check_weights(signed, bytes(flipped))
    with pytest.raises(ArtifactIntegrityError, match="bytes"):
        check_weights(signed, WEIGHTS[:-1])
    path = tmp_path / "model.safetensors"
    path.write_bytes(bytes(flipped))
    with pytest.raises(InvalidInputError):
        check_weights(signed, path)


def test_swapped_weights_hash_in_a_signed_manifest_is_refused(pair: tuple[bytes, bytes]) -> None:
    signed = sign_manifest(manifest(), pair[0])
    other = b"other weights"
    forged = ModelManifest.from_dict(
        {**signed.to_dict(), "weights": {"file": "model.safetensors",
                                         "sha256": sha256_bytes(other), "size": len(other)}}
    )  # fmt: skip
    with pytest.raises(ManifestSignatureError):
        verify_manifest(forged, TrustedKeys([pair[1]]))


def test_wrong_key_and_unknown_signer_are_refused(pair: tuple[bytes, bytes]) -> None:
    other_private, other_public = generate_keypair()
    by_other = sign_manifest(manifest(), other_private)
    with pytest.raises(ManifestSignatureError, match="not trusted"):
        verify_manifest(by_other, TrustedKeys([pair[1]]))
    # The other key's signature under the trusted key's id: the id matches, the signature fails.
    impostor = by_other.with_signature(key_id(pair[1]), by_other.signature)
    with pytest.raises(ManifestSignatureError, match="does not verify"):
        verify_manifest(impostor, TrustedKeys([pair[1]]))
    with pytest.raises(RefusedError, match="not signed"):
        verify_manifest(manifest(), TrustedKeys([pair[1], other_public]))


@pytest.mark.parametrize(
    "change",
    [
        {"kind": "something-else"},
        {"schema_version": 2},
        {"extra": 1},
        {"weights": {"file": "model.pt", "sha256": "0" * 64, "size": 1}},
        {"weights": {"file": "model.safetensors", "sha256": "0" * 64, "size": 0}},
        {"name": "../etc"},
        {"metrics": []},
    ],
)
def test_malformed_manifests_are_refused(pair: tuple[bytes, bytes], change: dict) -> None:
    doc = {**sign_manifest(manifest(), pair[0]).to_dict(), **change}
    with pytest.raises(ManifestError):
        ModelManifest.from_dict(doc)


def test_nan_metrics_cannot_be_serialised() -> None:
    with pytest.raises(ManifestError, match="NaN"):
        manifest(metrics={"epe_m": float("nan")}).to_json()


def test_keygen_writes_a_private_key_mode_0600_and_its_public_key(tmp_path: Path) -> None:
    key_path, pub_path, kid = write_signing_key(tmp_path / "keys" / "signing.key")
    assert stat.S_IMODE(key_path.stat().st_mode) == 0o600
    public = parse_public_key(str(pub_path))
    assert key_id(public) == kid
    assert parse_public_key(public.hex()) == public
    signed = sign_manifest(manifest(), load_private_key(key_path))
    verify_manifest(signed, TrustedKeys.parse([str(pub_path)]))
