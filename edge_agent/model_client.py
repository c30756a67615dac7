"""The model client: fetch the latest promoted model over Zenoh, verify it, install, hot-swap.

One :meth:`ModelClient.step`:

1. asks ``visc/v1/models/{name}/manifest`` for the offer (the latest signed release record and
   the signed manifest it names) and verifies both signatures against the trusted keys
   (``edge.model_keys``) and that the record names exactly that manifest — before anything else
   is fetched;
2. refuses a record that has expired, or whose sequence is lower than the one accepted before
   (a replayed or downgraded answer: the running model keeps running);
3. if that version already runs (the record is then accepted, raising the sequence), or was
   refused before, stops there;
4. fetches ``.../{version}/blob/0, 1, ...`` until it holds the manifest's size, then checks size
   and sha256;
5. writes ``models/{name}/{version}/model.safetensors`` and ``manifest.json`` in the spool
   (temporary file, fsync, rename; the manifest last), loads the weights with safetensors,
   smoke-tests the network, swaps it in, then writes the accepted record to
   ``models/{name}/release.json`` and only then points ``models/{name}/current`` at it.

The accepted sequence survives a restart in ``release.json`` (atomic writes): a crash between the
two files leaves a record at least as new as ``current``, which is safe (the same record is
accepted again, a lower one refused).

A bad signature, a corrupted blob, or a model that will not load or fails its smoke test is
refused: the running model keeps running and the error shows in telemetry. A version that will
not load or fails its smoke test is remembered and never fetched again; a bad signature or a
corrupted transfer may be a passing fault, so the next poll tries again. On start the client
loads ``current`` from disk, verifying it again, so a vehicle runs its model offline after a
reboot.

With ``poll_s`` set, a step asks at most every ``poll_s`` seconds (else it returns
``waiting``), unless :meth:`ModelClient.notify` was called since — the agent calls it when the
model server announces a new latest manifest (a put on the manifest key), so a vehicle hears of
a promotion or rollback at once and polling is only the fallback.
"""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import zenoh

from edge_agent.errors import ModelLoadError, SpoolError
from edge_agent.model_runtime import LoadedModel, ModelSlot, load_network
from edge_agent.state import write_atomic
from shared.errors import InvalidInputError, NotFoundError, RefusedError, UnavailableError
from shared.ids import model_name
from shared.models import (
    MANIFEST_FILE,
    RELEASE_FILE,
    WEIGHTS_FILE,
    ArtifactIntegrityError,
    ModelManifest,
    ModelOffer,
    ModelRelease,
    TrustedKeys,
    check_fresh,
    check_weights,
    verify_manifest,
    verify_offer,
)
from shared.transport.keys import model_blob_key, model_manifest_key
from shared.transport.rpc import request

Outcome = Literal["updated", "current", "refused", "none", "failed", "waiting"]


@dataclass(frozen=True)
class ModelUpdate:
    """What one step did; ``error`` says why for ``refused``, ``none`` and ``failed``."""

    outcome: Outcome
    version: str | None = None
    error: str = ""


@dataclass
class ModelStatus:
    """Counters and the last problem, for telemetry."""

    updates: int = 0
    refused: dict[str, str] = field(default_factory=dict)  # version -> why
    last_error: str = ""
    checks: int = 0
    sequence: int = 0  # the highest release sequence accepted (0: none yet)


class ModelClient:
    """Keeps ``slot`` running the latest promoted, verified version of model ``name``."""

    def __init__(
        self,
        session: zenoh.Session | None,
        name: str,
        trusted: TrustedKeys,
        folder: Path,
        slot: ModelSlot,
        *,
        timeout_s: float = 10.0,
        poll_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.session = session
        self.name = model_name(name)
        self.trusted = trusted
        self.folder = Path(folder) / self.name
        self.slot = slot
        self.timeout_s = timeout_s
        self.status = ModelStatus()
        self.poll_s = poll_s
        self.clock = clock
        self.wall_clock = wall_clock
        self.accepted: ModelRelease | None = None
        self._booted = False
        self._last_check: float | None = None
        self._wake = threading.Event()

    def notify(self) -> None:
        """Ask on the next step, whatever ``poll_s`` says (a new manifest was announced)."""
        self._wake.set()

    # --- the step ---------------------------------------------------------------------------
    def step(self) -> ModelUpdate:
        """Check for a new version once and install it if it verifies, loads and runs."""
        if not self._booted:
            self._booted = True
            self.load_local()
        if self.session is None:
            return ModelUpdate("failed", error="no session")
        now = self.clock()
        due = (
            self._last_check is None or self.poll_s is None or now - self._last_check >= self.poll_s
        )
        if not due and not self._wake.is_set():
            return ModelUpdate("waiting")
        self._wake.clear()
        self._last_check = now
        self.status.checks += 1
        try:
            offer = self.fetch_offer()
        except NotFoundError as err:
            return ModelUpdate("none", error=str(err))
        except RefusedError as err:  # a bad or untrusted signature: refuse, keep running
            return self._refused(None, err)
        except (UnavailableError, InvalidInputError) as err:
            self.status.last_error = str(err)
            return ModelUpdate("failed", error=str(err))
        manifest, release = offer.manifest, offer.release
        version = manifest.version
        try:  # a replay, a downgrade or an expired record: refused, asked again next poll
            check_fresh(release, self.accepted, self.wall_clock())
        except RefusedError as err:
            return self._refused(None, err, version)
        running = self.slot.current
        if running is not None and running.version == version:
            try:
                self.accept(release)
            except SpoolError as err:
                self.status.last_error = str(err)
                return ModelUpdate("failed", version, str(err))
            return ModelUpdate("current", version)
        if version in self.status.refused:
            return ModelUpdate("refused", version, self.status.refused[version])
        try:
            weights = self.fetch_weights(manifest)
            self.install(manifest, weights, release)
        except ModelLoadError as err:  # this version cannot run here: never fetched again
            return self._refused(version, err)
        except ArtifactIntegrityError as err:  # corrupted on the way: refused, retried next poll
            return self._refused(None, err, version)
        except (UnavailableError, NotFoundError, InvalidInputError, SpoolError) as err:
            self.status.last_error = str(err)
            return ModelUpdate("failed", version, str(err))
        self.status.updates += 1
        self.status.last_error = ""
        return ModelUpdate("updated", version)

    def _refused(
        self, remember: str | None, err: Exception, version: str | None = None
    ) -> ModelUpdate:
        """Refuse (the running model stays); ``remember`` a version never to fetch again."""
        self.status.last_error = str(err)
        if remember is not None:
            self.status.refused[remember] = str(err)
        return ModelUpdate("refused", remember or version, str(err))

    # --- the pieces -------------------------------------------------------------------------
    def fetch_offer(self) -> ModelOffer:
        """The latest release record and manifest, both verified (a RefusedError if not)."""
        if self.session is None:
            raise UnavailableError(f"model {self.name}: no Zenoh session")
        key = model_manifest_key(self.name)
        reply = request(self.session, key, timeout_s=self.timeout_s)
        offer = ModelOffer.from_json(reply.payload, f"offer from {key}")
        if offer.release.name != self.name:
            raise ArtifactIntegrityError(f"{key} answered a release of model {offer.release.name}")
        verify_offer(offer, self.trusted)
        return offer

    def accept(self, release: ModelRelease) -> None:
        """Keep ``release`` as the newest accepted (on disk first) if it raises the sequence."""
        if self.accepted is not None and release.sequence <= self.accepted.sequence:
            return
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise SpoolError(f"{self.folder}: cannot create the model folder: {err}") from err
        write_atomic(self.folder / RELEASE_FILE, release.to_json())
        self.accepted = release
        self.status.sequence = release.sequence

    def fetch_weights(self, manifest: ModelManifest) -> bytes:
        """Every blob of the manifest's version, checked against its size and sha256."""
        if self.session is None:
            raise UnavailableError(f"model {self.name}: no Zenoh session")
        size = manifest.weights.size
        parts: list[bytes] = []
        have = 0
        index = 0
        while have < size:
            key = model_blob_key(manifest.name, manifest.version, index)
            blob = request(self.session, key, timeout_s=self.timeout_s).payload
            if not blob:
                raise ArtifactIntegrityError(f"{key}: empty blob before the end of the weights")
            parts.append(blob)
            have += len(blob)
            index += 1
            if have > size:
                break  # check_weights reports the size
        data = b"".join(parts)
        check_weights(manifest, data)
        return data

    def install(
        self, manifest: ModelManifest, weights: bytes, release: ModelRelease | None = None
    ) -> LoadedModel:
        """Write the version to disk, load it, swap it in, keep ``release`` as accepted, then
        make it ``current`` on disk."""
        loaded = load_network(manifest, weights)  # refuse before touching the disk
        where = self.folder / manifest.version
        try:
            where.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise SpoolError(f"{where}: cannot create the model folder: {err}") from err
        write_atomic(where / WEIGHTS_FILE, weights)
        write_atomic(where / MANIFEST_FILE, manifest.to_json())
        self.slot.swap(loaded)
        if release is not None:
            self.accept(release)
        write_atomic(self.folder / "current", manifest.version.encode() + b"\n")
        self._prune(keep={manifest.version, *self._previous_version()})
        return loaded

    def _previous_version(self) -> set[str]:
        previous = self.slot.previous
        return {previous.version} if previous is not None else set()

    def _prune(self, keep: set[str]) -> None:
        """Remove installed versions other than ``keep`` (the running one and its fallback)."""
        for path in self.folder.iterdir():
            if path.is_dir() and path.name not in keep:
                shutil.rmtree(path, ignore_errors=True)

    def load_accepted(self) -> ModelRelease | None:
        """The release record accepted before this start (``release.json``), or None.

        Its signature is not checked again: it was verified before it was written, and a key
        since withdrawn must not lower the sequence (which would reopen replays).
        """
        path = self.folder / RELEASE_FILE
        try:
            self.accepted = ModelRelease.from_json(path.read_bytes(), str(path))
        except FileNotFoundError:
            return None
        except (OSError, InvalidInputError) as err:
            self.status.last_error = f"accepted release record unusable: {err}"
            return None
        self.status.sequence = self.accepted.sequence
        return self.accepted

    def load_local(self) -> LoadedModel | None:
        """Load the accepted release record and the version ``current`` names on disk
        (verified again); the model, or None."""
        self.load_accepted()
        pointer = self.folder / "current"
        try:
            version = pointer.read_text().strip()
            where = self.folder / version
            manifest = ModelManifest.from_json((where / MANIFEST_FILE).read_bytes())
            verify_manifest(manifest, self.trusted)
            weights = (where / WEIGHTS_FILE).read_bytes()
            check_weights(manifest, weights)
            loaded = load_network(manifest, weights)
        except FileNotFoundError:
            return None
        except (OSError, InvalidInputError, RefusedError) as err:
            self.status.last_error = f"installed model unusable: {err}"
            return None
        self.slot.swap(loaded)
        return loaded
