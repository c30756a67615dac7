"""The offer: what ``visc/v1/models/{name}/manifest`` answers (and announces), in one reply.

An offer carries the latest signed release record and the signed manifest it names, together,
so a vehicle checks both from one answer (no window between two queries in which a promotion
could change what the second one returns)::

    {"schema_version": 1, "kind": "visc-model-offer", "release": {...}, "manifest": {...}}

:func:`verify_offer` checks, in order: the release's signature, that it names exactly this
manifest (name, version, sha256 of the canonical manifest), and the manifest's own signature.
Freshness against what the vehicle accepted before is :func:`shared.releases.check_fresh`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

from shared.releases.errors import ModelPackError, ReleaseError
from shared.releases.manifest import ModelManifest, canonical_json, parse_json
from shared.releases.release import ModelRelease, check_binding, verify_release
from shared.releases.signing import TrustedKeys, verify_manifest

OFFER_SCHEMA_VERSION: Final = 1
OFFER_KIND: Final = "visc-model-offer"


@dataclass(frozen=True)
class ModelOffer:
    """A release record and the manifest it names."""

    release: ModelRelease
    manifest: ModelManifest

    def to_json(self) -> bytes:
        doc = {
            "schema_version": OFFER_SCHEMA_VERSION,
            "kind": OFFER_KIND,
            "release": self.release.to_dict(),
            "manifest": self.manifest.to_dict(),
        }
        return canonical_json(doc, f"offer of model {self.release.name}")

    @classmethod
    def from_json(cls, data: bytes, what: str = "model offer") -> ModelOffer:
        """Parse an offer; its parts are parsed (not verified) as well."""
        doc = parse_json(data, ReleaseError, what)
        if (
            not isinstance(doc, Mapping)
            or doc.get("kind") != OFFER_KIND
            or doc.get("schema_version") != OFFER_SCHEMA_VERSION
            or set(doc) != {"schema_version", "kind", "release", "manifest"}
        ):
            raise ReleaseError(
                f"{what}: not a version-{OFFER_SCHEMA_VERSION} {OFFER_KIND} "
                "(a model server older than release records answers a bare manifest)"
            )
        try:
            release = ModelRelease.from_dict(doc["release"], f"{what}: release")
            manifest = ModelManifest.from_dict(doc["manifest"], f"{what}: manifest")
        except ModelPackError as err:
            raise ReleaseError(str(err)) from err
        return cls(release, manifest)


def verify_offer(offer: ModelOffer, trusted: TrustedKeys | Mapping[str, bytes]) -> None:
    """Release signature, release-to-manifest binding, manifest signature; else RefusedError."""
    verify_release(offer.release, trusted)
    check_binding(offer.release, offer.manifest)
    verify_manifest(offer.manifest, trusted)
