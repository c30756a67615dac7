"""The installed versions of one model on a vehicle's disk, each verified again before it runs.

Layout (``SPOOL/models/{name}/``)::

    current                      the version to run (one line)
    release.json                 the accepted release state (:mod:`edge_agent.release_state`)
    {version}/model.safetensors  the weights
    {version}/manifest.json      the signed manifest
    {version}/release.json       the signed release record that installed (or last named) it

At most two versions are kept: the one to run and one fallback. A version is loaded only after
its manifest verifies against the trusted keys and names this model and version, its weights
match the manifest's size and sha256, and the network loads and passes its smoke inference; a
fallback must also carry a release record that verifies, names exactly its manifest and is not
below the provisioned minimum.

**Withdrawn versions.** When a release names a version ``V`` and the vehicle goes to it, every
other installed version that is *newer than* ``V`` is withdrawn (a rollback, or the operator
promoting an older version again, takes the fleet back from it) and deleted before the release
is accepted, so it can never run again as a fallback. ``U`` is newer than ``V`` when ``V`` was
installed here before under a lower release sequence than ``U``'s (going back to it), or when
``U``'s signed manifest was made later than ``V``'s. A version superseded by a newer one (a
promotion) stays as the fallback. Not covered: a rollback to a version this vehicle never
installed *and* made later than the one withdrawn (only possible when versions are promoted
out of the order they were made).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from edge_agent.errors import SpoolError
from edge_agent.state import write_atomic
from shared.errors import VISCError
from shared.files import fsync_dir
from shared.ids import model_version
from shared.releases import (
    MANIFEST_FILE,
    MAX_RECORD_BYTES,
    RELEASE_FILE,
    WEIGHTS_FILE,
    ArtifactIntegrityError,
    ModelManifest,
    ModelRelease,
    StaleReleaseError,
    TrustedKeys,
    check_binding,
    check_weights,
    parse_stamp,
    verify_manifest,
    verify_release,
)

if TYPE_CHECKING:
    from edge_agent.model_runtime import LoadedModel

CURRENT_FILE = "current"
#: The spool's folder of installed models (``SPOOL/models/{name}``).
MODELS_DIR = "models"


def _read_record(path: Path) -> bytes:
    """A small file's bytes, at most one byte over the record bound (the parser says so)."""
    with open(path, "rb") as f:
        return f.read(MAX_RECORD_BYTES + 1)


class InstalledModels:
    """The folder ``models/{name}`` of one model."""

    def __init__(self, folder: Path, name: str) -> None:
        self.folder = folder
        self.name = name

    # --- reading ----------------------------------------------------------------------------
    def current(self) -> str:
        """The version ``current`` names (FileNotFoundError when there is none)."""
        pointer = self.folder / CURRENT_FILE
        text = _read_record(pointer).decode("utf-8", "replace").strip()
        try:
            return model_version(text)
        except VISCError as err:
            raise ArtifactIntegrityError(f"{pointer}: does not name a version: {err}") from err

    def versions(self) -> list[str]:
        """The installed version folders (names that are valid versions)."""
        try:
            entries = list(self.folder.iterdir())
        except FileNotFoundError:
            return []
        found = []
        for path in entries:
            try:
                if path.is_dir():
                    found.append(model_version(path.name))
            except VISCError:
                continue
        return sorted(found)

    def manifest(self, version: str) -> ModelManifest:
        """The version's manifest as stored (not verified), checked to be this one's."""
        path = self.folder / version / MANIFEST_FILE
        manifest = ModelManifest.from_json(_read_record(path), str(path))
        if (manifest.name, manifest.version) != (self.name, version):
            raise ArtifactIntegrityError(
                f"{path}: the manifest of {manifest.name} {manifest.version}, not {version}"
            )
        return manifest

    def release(self, version: str) -> ModelRelease:
        """The release record stored with the version (not verified)."""
        path = self.folder / version / RELEASE_FILE
        return ModelRelease.from_json(_read_record(path), str(path))

    def installed_ns(self, version: str) -> int:
        """When ``version``'s files were last written here (its manifest is written last), in
        epoch ns (OSError when it is not installed)."""
        return (self.folder / version / MANIFEST_FILE).stat().st_mtime_ns

    def sequence(self, version: str) -> int:
        """The stored release sequence of ``version``, or 0 when it has no readable record."""
        try:
            return self.release(version).sequence
        except (OSError, VISCError):
            return 0

    def load(
        self, version: str, trusted: TrustedKeys, *, fallback: bool = False, minimum: int = 0
    ) -> LoadedModel:
        """Verify ``version`` again and load it; a ``fallback`` needs its release record too.

        Raises:
            OSError, VISCError: why the version cannot run (the message names the file).
        """
        manifest = self.manifest(version)
        verify_manifest(manifest, trusted)
        if fallback:
            release = self.release(version)
            verify_release(release, trusted)
            check_binding(release, manifest)
            if release.sequence < minimum:
                raise StaleReleaseError(
                    f"{self.folder / version}: installed under release {release.sequence}, "
                    f"below the minimum release {minimum}"
                )
        path = self.folder / version / WEIGHTS_FILE
        if path.stat().st_size != manifest.weights.size:  # before reading a file of any size
            check_weights(manifest, path)
        weights = path.read_bytes()
        check_weights(manifest, weights)
        from edge_agent.model_runtime import load_network  # torch: only to run a model

        return load_network(manifest, weights)

    def fallbacks(self, exclude: str | None) -> list[str]:
        """Installed versions other than ``exclude``, highest release sequence first."""
        others = [v for v in self.versions() if v != exclude]
        return sorted(others, key=lambda v: (self.sequence(v), v), reverse=True)

    def newer_than(self, target: ModelManifest) -> list[str]:
        """Installed versions a move to ``target`` withdraws (see the module docstring)."""
        target_seq = self.sequence(target.version)
        made = _made(target)
        withdrawn = []
        for version in self.versions():
            if version == target.version:
                continue
            try:
                other = self.manifest(version)
            except (OSError, VISCError):
                withdrawn.append(version)  # unreadable: never a usable fallback
                continue
            later_here = target_seq > 0 and self.sequence(version) > target_seq
            other_made = _made(other)
            made_later = made is not None and other_made is not None and other_made > made
            if later_here or made_later:
                withdrawn.append(version)
        return withdrawn

    # --- writing ----------------------------------------------------------------------------
    def write(self, manifest: ModelManifest, weights: bytes, release: ModelRelease | None) -> None:
        """Write a version's files (weights, its release record, the manifest last)."""
        where = self.folder / manifest.version
        try:
            where.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise SpoolError(f"{where}: cannot create the model folder: {err}") from err
        write_atomic(where / WEIGHTS_FILE, weights)
        if release is not None:
            write_atomic(where / RELEASE_FILE, release.to_json())
        write_atomic(where / MANIFEST_FILE, manifest.to_json())

    def point_current(self, version: str) -> None:
        write_atomic(self.folder / CURRENT_FILE, version.encode() + b"\n")

    def prune(self, keep: set[str]) -> None:
        """Delete every version folder not in ``keep``, durably (a SpoolError if one stays)."""
        for version in self.versions():
            if version in keep:
                continue
            try:
                shutil.rmtree(self.folder / version)
            except FileNotFoundError:
                continue
            except OSError as err:
                raise SpoolError(f"{self.folder / version}: cannot remove: {err}") from err
        if os.path.isdir(self.folder):
            fsync_dir(self.folder)


def _made(manifest: ModelManifest) -> float | None:
    """When the manifest was made (epoch seconds), or None when it does not say."""
    try:
        return parse_stamp(manifest.created_at, "created_at")
    except VISCError:
        return None
