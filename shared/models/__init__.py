"""Signed model manifests: the record of a published model, its signature and integrity checks.

The trainer builds and signs a :class:`ModelManifest` when it publishes a model; the edge agent
verifies it against its trusted keys (:class:`TrustedKeys`) and checks the weights against it
before it loads them (DESIGN §3, Models).
"""

from shared.models.errors import (
    ArtifactIntegrityError,
    ManifestError,
    ManifestSignatureError,
    ModelPackError,
    PublicKeyError,
)
from shared.models.manifest import (
    KIND,
    MANIFEST_FILE,
    MAX_WEIGHTS_BYTES,
    SCHEMA_VERSION,
    WEIGHTS_FILE,
    ModelManifest,
    WeightsInfo,
    canonical_json,
    finite_metrics,
    utc_stamp,
)
from shared.models.signing import (
    PUBLIC_SUFFIX,
    TrustedKeys,
    check_weights,
    key_id,
    parse_public_key,
    sign_manifest,
    signed_message,
    verify_manifest,
    write_signing_key,
)

__all__ = [
    "KIND",
    "MANIFEST_FILE",
    "MAX_WEIGHTS_BYTES",
    "PUBLIC_SUFFIX",
    "SCHEMA_VERSION",
    "WEIGHTS_FILE",
    "ArtifactIntegrityError",
    "ManifestError",
    "ManifestSignatureError",
    "ModelManifest",
    "ModelPackError",
    "PublicKeyError",
    "TrustedKeys",
    "WeightsInfo",
    "canonical_json",
    "check_weights",
    "finite_metrics",
    "key_id",
    "parse_public_key",
    "sign_manifest",
    "signed_message",
    "utc_stamp",
    "verify_manifest",
    "write_signing_key",
]
