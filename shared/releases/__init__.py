"""Signed model manifests: the record of a published model, its signature and integrity checks.

The trainer builds and signs a :class:`ModelManifest` when it publishes a model; the edge agent
verifies it against its trusted keys (:class:`TrustedKeys`) and checks the weights against it
before it loads them (DESIGN §3, Models). A signed :class:`ModelRelease` (sequence, issue time,
optional expiry) says which manifest is the latest, so an edge refuses replays and downgrades;
the model server answers both in one :class:`ModelOffer`.
"""

from shared.releases.errors import (
    ArtifactIntegrityError,
    ManifestError,
    ManifestSignatureError,
    ModelPackError,
    PublicKeyError,
    ReleaseError,
    ReleaseRefusedError,
    ReleaseStateError,
    StaleReleaseError,
)
from shared.releases.manifest import (
    KIND,
    MANIFEST_FILE,
    MAX_RECORD_BYTES,
    MAX_RECORD_DEPTH,
    MAX_WEIGHTS_BYTES,
    SCHEMA_VERSION,
    WEIGHTS_FILE,
    ModelManifest,
    WeightsInfo,
    canonical_json,
    utc_stamp,
)
from shared.releases.offer import OFFER_KIND, ModelOffer, verify_offer
from shared.releases.release import (
    RELEASE_FILE,
    RELEASE_KIND,
    ModelRelease,
    check_binding,
    check_fresh,
    manifest_digest,
    parse_stamp,
    sign_release,
    verify_release,
)
from shared.releases.signing import (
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
    "MAX_RECORD_BYTES",
    "MAX_RECORD_DEPTH",
    "MAX_WEIGHTS_BYTES",
    "OFFER_KIND",
    "PUBLIC_SUFFIX",
    "RELEASE_FILE",
    "RELEASE_KIND",
    "SCHEMA_VERSION",
    "WEIGHTS_FILE",
    "ArtifactIntegrityError",
    "ManifestError",
    "ManifestSignatureError",
    "ModelManifest",
    "ModelOffer",
    "ModelPackError",
    "ModelRelease",
    "PublicKeyError",
    "ReleaseError",
    "ReleaseRefusedError",
    "ReleaseStateError",
    "StaleReleaseError",
    "TrustedKeys",
    "WeightsInfo",
    "canonical_json",
    "check_binding",
    "check_fresh",
    "check_weights",
    "key_id",
    "manifest_digest",
    "parse_public_key",
    "parse_stamp",
    "sign_manifest",
    "sign_release",
    "signed_message",
    "utc_stamp",
    "verify_manifest",
    "verify_offer",
    "verify_release",
    "write_signing_key",
]
