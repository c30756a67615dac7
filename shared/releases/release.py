"""The release record: a signed statement that one manifest is a model's latest, and since when.

A manifest's signature proves who made a version, not that it is still the one to run; an old
signed manifest replayed by anyone able to answer on ``visc/v1/models/**`` would install. A
:class:`ModelRelease` closes that gap: it names a model, the version to run and the sha256 of
that version's canonical manifest, with a per-model ``sequence`` that every new release (a
promotion, a rollback, a refresh) raises by one, an issue time and an optional expiry. The edge
keeps the highest sequence it accepted and refuses a lower one (a replay or a downgrade) and an
expired record, so a legitimate rollback, being a *new* release naming an older version, still
reaches it. The signature is ed25519 over ``visc-model-release\\n`` followed by the canonical
JSON of the record without ``signature`` (a domain of its own, so a manifest signature can never
pass for a release signature).

JSON form (``to_dict``)::

    {"schema_version": 1, "kind": "visc-model-release", "name": ..., "version": ...,
     "sequence": 7, "manifest_sha256": ..., "issued_at": "2026-12-13T13:20:00Z",
     "expires_at": "" | "2026-12-14T13:20:00Z", "signer": "<key id>", "signature": "<base64>"}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import Any, Final

from shared.errors import InvalidInputError
from shared.ids import model_name, model_version, sha256_bytes, validate_sha256
from shared.protocol.signing import public_key_of
from shared.releases.errors import ReleaseError, ReleaseRefusedError, StaleReleaseError
from shared.releases.manifest import ModelManifest, canonical_json, check_record, parse_json
from shared.releases.signing import TrustedKeys, key_id, sign_detached, verify_detached

RELEASE_SCHEMA_VERSION: Final = 1
RELEASE_KIND: Final = "visc-model-release"
RELEASE_FILE: Final = "release.json"
RELEASE_DOMAIN: Final = b"visc-model-release\n"
_STAMP: Final = "%Y-%m-%dT%H:%M:%SZ"
_FIELDS: Final = frozenset(
    {"schema_version", "kind", "name", "version", "sequence", "manifest_sha256", "issued_at",
     "expires_at", "signer", "signature"}
)  # fmt: skip


def parse_stamp(stamp: str, what: str) -> float:
    """Epoch seconds of a ``YYYY-MM-DDTHH:MM:SSZ`` stamp."""
    try:
        return datetime.strptime(stamp, _STAMP).replace(tzinfo=UTC).timestamp()
    except (TypeError, ValueError) as err:
        raise ReleaseError(f"{what}: {stamp!r} is not a YYYY-MM-DDTHH:MM:SSZ time") from err


def manifest_digest(manifest: ModelManifest) -> str:
    """The sha256 of a manifest's canonical bytes (what a release binds)."""
    return sha256_bytes(manifest.to_json())


@dataclass(frozen=True)
class ModelRelease:
    """Release ``sequence`` of model ``name``: run ``version`` (whose manifest has that sha256)."""

    name: str
    version: str
    sequence: int
    manifest_sha256: str
    issued_at: str
    expires_at: str = ""
    signer: str = ""
    signature: str = ""

    def __post_init__(self) -> None:
        what = f"release record of model {self.name!r}"
        try:
            model_name(self.name)
            model_version(self.version)
            validate_sha256(self.manifest_sha256)
        except InvalidInputError as err:
            raise ReleaseError(f"{what}: {err}") from err
        seq = self.sequence
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 < seq < 1 << 63:
            raise ReleaseError(f"{what}: sequence {seq!r} is not an integer in 1..2**63-1")
        issued = parse_stamp(self.issued_at, f"{what}: issued_at")
        if self.expires_at and parse_stamp(self.expires_at, f"{what}: expires_at") <= issued:
            raise ReleaseError(f"{what}: expires_at {self.expires_at} is not after issued_at")

    @property
    def signed(self) -> bool:
        return bool(self.signer and self.signature)

    def expired(self, now_s: float) -> bool:
        """Whether an expiry is set and ``now_s`` (epoch seconds) has reached it."""
        return bool(self.expires_at) and now_s >= parse_stamp(self.expires_at, "expires_at")

    def body(self) -> dict[str, Any]:
        """The JSON form without ``signature``: what the signature covers."""
        return {
            "schema_version": RELEASE_SCHEMA_VERSION,
            "kind": RELEASE_KIND,
            "name": self.name,
            "version": self.version,
            "sequence": self.sequence,
            "manifest_sha256": self.manifest_sha256,
            "issued_at": self.issued_at,
            "expires_at": self.expires_at,
            "signer": self.signer,
        }

    def to_dict(self) -> dict[str, Any]:
        return {**self.body(), "signature": self.signature}

    def to_json(self) -> bytes:
        return canonical_json(self.to_dict(), f"release {self.name} {self.sequence}")

    @classmethod
    def from_dict(cls, doc: Any, what: str = "release record") -> ModelRelease:
        """Parse the JSON form; unknown or missing fields and other versions are refused."""
        doc = check_record(doc, RELEASE_KIND, RELEASE_SCHEMA_VERSION, _FIELDS, ReleaseError, what)
        strings = ("name", "version", "manifest_sha256", "issued_at", "expires_at", "signer",
                   "signature")  # fmt: skip
        if not all(isinstance(doc[k], str) for k in strings):
            raise ReleaseError(f"{what}: a field has the wrong type")
        return cls(**{k: doc[k] for k in (*strings, "sequence")})

    @classmethod
    def from_json(cls, data: bytes, what: str = "release record") -> ModelRelease:
        doc = parse_json(data, ReleaseError, what)
        return cls.from_dict(doc, what)


def release_message(release: ModelRelease) -> bytes:
    """The bytes a release's signature covers."""
    return RELEASE_DOMAIN + canonical_json(release.body(), f"release {release.name}")


def sign_release(release: ModelRelease, private_key: bytes) -> ModelRelease:
    """``release`` signed with the 32-byte ed25519 ``private_key`` (its key id as signer)."""
    unsigned = replace(release, signer=key_id(public_key_of(private_key)), signature="")
    signer, signature = sign_detached(release_message(unsigned), private_key)
    return replace(unsigned, signer=signer, signature=signature)


def verify_release(release: ModelRelease, trusted: TrustedKeys | Mapping[str, bytes]) -> None:
    """Check that a trusted key signed exactly this record, or raise ReleaseRefusedError."""
    verify_detached(
        release_message(release),
        release.signer,
        release.signature,
        trusted,
        ReleaseRefusedError,
        f"release {release.sequence} of model {release.name}",
    )


def check_binding(release: ModelRelease, manifest: ModelManifest) -> None:
    """Check that ``release`` names exactly ``manifest`` (name, version, canonical sha256)."""
    digest = manifest_digest(manifest)
    if (manifest.name, manifest.version, digest) != (
        release.name,
        release.version,
        release.manifest_sha256,
    ):
        raise ReleaseRefusedError(
            f"release {release.sequence} of model {release.name} names {release.version} "
            f"(manifest sha256 {release.manifest_sha256[:12]}), not the manifest served with it: "
            f"{manifest.name} {manifest.version} (sha256 {digest[:12]})"
        )


def check_fresh(
    release: ModelRelease, accepted: ModelRelease | None, now_s: float, minimum: int = 0
) -> None:
    """Refuse an expired record, one below ``minimum`` (the sequence a vehicle was provisioned
    with, so a first boot does not trust any old signed record), or one older than (or
    conflicting with) the one accepted.

    Raises:
        StaleReleaseError: expired, below the minimum, a lower sequence (replay or downgrade),
            or the accepted sequence naming something else.
    """
    what = f"release {release.sequence} of model {release.name} ({release.version})"
    if release.expired(now_s):
        raise StaleReleaseError(f"{what} expired at {release.expires_at}")
    if release.sequence < minimum:
        raise StaleReleaseError(
            f"{what} is below the minimum release {minimum} this vehicle was provisioned with: "
            "a replayed or downgraded record"
        )
    if accepted is None:
        return
    if release.sequence < accepted.sequence:
        raise StaleReleaseError(
            f"{what} is older than release {accepted.sequence} ({accepted.version}) accepted "
            "already: a replayed or downgraded record"
        )
    if release.sequence == accepted.sequence and (
        release.version != accepted.version or release.manifest_sha256 != accepted.manifest_sha256
    ):
        raise StaleReleaseError(
            f"{what}: sequence {release.sequence} was accepted already for {accepted.version}"
        )
