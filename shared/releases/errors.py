"""Errors of signed model manifests; each is also the ``shared.errors`` class of its exit code."""

from __future__ import annotations

from shared.errors import InvalidInputError, RefusedError, VISCError


class ModelPackError(VISCError):
    """Base class of the model-manifest errors."""


class ManifestError(ModelPackError, InvalidInputError):
    """A manifest that is not a well-formed version-1 model manifest."""


class ManifestSignatureError(ModelPackError, RefusedError):
    """A manifest that is unsigned, signed by an untrusted key, or whose signature fails."""


class ArtifactIntegrityError(ModelPackError, InvalidInputError):
    """Weights whose size or sha256 is not the one the manifest names."""


class PublicKeyError(ModelPackError, InvalidInputError):
    """A public key that is not 32 bytes of ed25519 (64 hex digits)."""


class ReleaseError(ModelPackError, InvalidInputError):
    """A release record (or an offer carrying one) that is not well formed."""


class ReleaseRefusedError(ModelPackError, RefusedError):
    """A release record that is unsigned, untrusted, forged, or names another manifest."""


class StaleReleaseError(ReleaseRefusedError):
    """A release record older than one accepted already (a replay or downgrade), or expired."""


class ReleaseStateError(ModelPackError, RefusedError):
    """A vehicle's accepted-release state that cannot be read: every release is refused until
    it is repaired or an operator clears it (a lost state would accept older records)."""
