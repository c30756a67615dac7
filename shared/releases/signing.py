"""Signing and verifying model manifests with ed25519, and the weights' integrity check.

The signature covers, as bytes, ``visc-model-manifest\\n`` followed by the canonical JSON of the
manifest without its ``signature`` field (:meth:`ModelManifest.body`), which names the signer's
key id; so the record, the weights' sha256 and size, and the signer are all bound. A key id is
the first 16 hex digits of the sha256 of the raw 32-byte public key.

Key files are those of :mod:`shared.protocol.signing` (PEM PKCS#8, mode 0600); the public key is
kept beside it as ``KEY.pub``, 64 hex digits. A verifier holds a set of trusted public keys
(:class:`TrustedKeys`); a manifest signed by any other key is refused.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Final

from shared.files import write_text_atomic
from shared.ids import sha256_bytes, sha256_file
from shared.protocol.signing import (
    generate_keypair,
    key_id,
    public_key_of,
    save_private_key,
    sign_detached,
    verify_detached,
)
from shared.releases.errors import ArtifactIntegrityError, ManifestSignatureError, PublicKeyError
from shared.releases.manifest import ModelManifest, canonical_json

DOMAIN: Final = b"visc-model-manifest\n"
PUBLIC_SUFFIX: Final = ".pub"
_HEX_KEY: Final = re.compile(r"[0-9a-fA-F]{64}")


def parse_public_key(text: str, what: str = "public key") -> bytes:
    """A public key from 64 hex digits, or from a file holding them (e.g. ``KEY.pub``)."""
    value = text.strip()
    if not _HEX_KEY.fullmatch(value):
        path = Path(value)
        try:
            value = path.read_text().strip()
        except (OSError, ValueError) as err:
            raise PublicKeyError(
                f"{what} {text!r}: neither 64 hex digits nor a readable key file: {err}"
            ) from err
        if not _HEX_KEY.fullmatch(value):
            raise PublicKeyError(f"{what} {path}: the file does not hold 64 hex digits")
    return bytes.fromhex(value)


def write_signing_key(path: Path | str) -> tuple[Path, Path, str]:
    """Make a fresh signing key: ``path`` (private, mode 0600) and ``path.pub`` (hex).

    Returns:
        The private key's path, the public key's path and the key id.
    """
    private, public = generate_keypair()
    key_path = save_private_key(path, private)
    pub_path = key_path.with_name(key_path.name + PUBLIC_SUFFIX)
    write_text_atomic(pub_path, public.hex() + "\n")
    return key_path, pub_path, key_id(public)


class TrustedKeys:
    """The public keys a verifier accepts, by key id."""

    def __init__(self, keys: Iterable[bytes] = ()) -> None:
        self._keys: dict[str, bytes] = {}
        for key in keys:
            if len(key) != 32:
                raise PublicKeyError(f"an ed25519 public key is 32 bytes, not {len(key)}")
            self._keys[key_id(key)] = key

    @classmethod
    def parse(cls, entries: Iterable[str]) -> TrustedKeys:
        """From hex keys or key files (the ``edge.model_keys`` setting)."""
        return cls(parse_public_key(e, "trusted model key") for e in entries)

    def get(self, kid: str) -> bytes | None:
        return self._keys.get(kid)

    def ids(self) -> list[str]:
        return sorted(self._keys)

    def __len__(self) -> int:
        return len(self._keys)


def signed_message(manifest: ModelManifest) -> bytes:
    """The bytes a manifest's signature covers."""
    return DOMAIN + canonical_json(manifest.body(), f"manifest {manifest.name} {manifest.version}")


def sign_manifest(manifest: ModelManifest, private_key: bytes) -> ModelManifest:
    """``manifest`` signed with the 32-byte ed25519 ``private_key`` (its key id as signer)."""
    unsigned = manifest.with_signature(key_id(public_key_of(private_key)), "")
    signer, signature = sign_detached(signed_message(unsigned), private_key)
    return unsigned.with_signature(signer, signature)


def verify_manifest(manifest: ModelManifest, trusted: TrustedKeys | Mapping[str, bytes]) -> None:
    """Check that a trusted key signed exactly this manifest, or raise ManifestSignatureError."""
    verify_detached(
        signed_message(manifest),
        manifest.signer,
        manifest.signature,
        trusted,
        ManifestSignatureError,
        f"model manifest {manifest.name} {manifest.version}",
    )


def check_weights(manifest: ModelManifest, data: bytes | Path) -> None:
    """Check weights (bytes or a file) against the manifest's size and sha256."""
    what = f"weights of model {manifest.name} {manifest.version}"
    if isinstance(data, Path):
        try:
            size = data.stat().st_size
        except OSError as err:
            raise ArtifactIntegrityError(f"{what}: cannot read {data}: {err}") from err
        digest = sha256_file(data) if size == manifest.weights.size else ""
    else:
        size, digest = len(data), sha256_bytes(data) if len(data) == manifest.weights.size else ""
    if size != manifest.weights.size:
        raise ArtifactIntegrityError(f"{what}: {size} bytes, manifest says {manifest.weights.size}")
    if digest != manifest.weights.sha256:
        raise ArtifactIntegrityError(
            f"{what}: sha256 {digest} is not the manifest's {manifest.weights.sha256}"
        )
