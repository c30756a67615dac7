"""The model client: fetch the latest promoted model over Zenoh, verify it, install, hot-swap.

One :meth:`ModelClient.step`:

1. asks ``visc/v1/models/{name}/manifest`` for the offer (the latest signed release record and
   the signed manifest it names; bounded JSON, a malformed offer is an input error, refused)
   and verifies both signatures against the trusted keys (``edge.model_keys``) and that the
   record names exactly that manifest — before anything else is fetched;
2. refuses a record that has expired, whose sequence is lower than the one accepted before (a
   replayed or downgraded answer: the running model keeps running) or lower than the minimum
   the vehicle was provisioned with (``edge.model_min_release``: first-boot trust), and every
   record while the release state on disk is corrupt (:mod:`edge_agent.release_state`);
3. if that version already runs (the record is then accepted, raising the sequence), or was
   refused before, stops there;
4. fetches ``.../{version}/blob/0, 1, ...`` until it holds the manifest's size, then checks size
   and sha256;
5. loads the weights with safetensors and smoke-tests the network, writes
   ``models/{name}/{version}/`` (weights, its release record, the manifest last: temporary
   file, fsync, rename), deletes the installed versions the move withdraws
   (:mod:`edge_agent.installed`: a rollback's) and all but one fallback, swaps it in, then
   writes the accepted record to ``models/{name}/release.json`` and only then points
   ``models/{name}/current`` at it.

The accepted sequence survives a restart in ``release.json`` (atomic writes): a crash between the
two files leaves a record at least as new as ``current``, which is safe (the same record is
accepted again, a lower one refused).

A bad signature, a corrupted blob, or a model that will not load or fails its smoke test is
refused: the running model keeps running and the error shows in telemetry. A version that will
not load or fails its smoke test is remembered and never fetched again; a bad signature or a
corrupted transfer may be a passing fault, so the next poll tries again. Every failure of a step
sets ``status.last_error``; none raises.

**At start** the client loads ``current`` from disk, verifying it again, so a vehicle runs its
model offline after a reboot. If that fails (tampered weights, a bad disk, a broken pointer) it
tries the other installed version (at most two are kept), highest release sequence first, with
the same checks plus its own signed release record, and runs the first that passes: telemetry
says ``model.state: fallback``, which version failed and why (``boot_failed``) and which runs
(``fallback``); the agent logs ``model_fallback``. A fallback was superseded by a newer
promotion, never withdrawn: a version a rollback took the fleet back from was deleted before
that rollback's release was accepted. The next poll fetches the released version again.

With ``poll_s`` set, a step asks at most every ``poll_s`` seconds (else it returns
``waiting``), unless :meth:`ModelClient.notify` was called since — the agent calls it when the
model server announces a new latest manifest (a put on the manifest key), so a vehicle hears of
a promotion or rollback at once and polling is only the fallback.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from edge_agent.errors import ModelLoadError, SpoolError
from edge_agent.installed import CURRENT_FILE, InstalledModels
from edge_agent.model_runtime import LoadedModel, ModelSlot, load_network
from edge_agent.release_state import ReleaseState, read_release_state, write_release_state
from shared.errors import (
    InvalidInputError,
    NotFoundError,
    RefusedError,
    UnavailableError,
    VISCError,
)
from shared.ids import model_name
from shared.releases import (
    ArtifactIntegrityError,
    ModelManifest,
    ModelOffer,
    ModelRelease,
    ReleaseStateError,
    TrustedKeys,
    check_fresh,
    check_weights,
    verify_offer,
)
from shared.transport.keys import model_blob_key, model_manifest_key
from shared.transport.rpc import request

Outcome = Literal["updated", "current", "refused", "none", "failed", "waiting"]
#: What runs: the released version, a fallback, nothing; or the release state is corrupt.
ModelState = Literal["running", "fallback", "no_model", "release_state_corrupt"]


@dataclass(frozen=True)
class ModelUpdate:
    """What one step did; ``error`` says why for ``refused``, ``none`` and ``failed``, and
    ``cause`` is the error's class (e.g. an InvalidInputError for a malformed offer)."""

    outcome: Outcome
    version: str | None = None
    error: str = ""
    cause: type[VISCError] | None = None


@dataclass
class ModelStatus:
    """Counters, the state and the last problem, for telemetry."""

    updates: int = 0
    refused: dict[str, str] = field(default_factory=dict)  # version -> why
    last_error: str = ""
    checks: int = 0
    sequence: int = 0  # the highest release sequence accepted (0: none yet)
    state: ModelState = "no_model"
    boot_failed: dict[str, str] = field(default_factory=dict)  # at start: version -> why
    fallback: str | None = None  # the version run because the released one failed at start
    release_state_error: str = ""  # why release.json is unusable ('' when it is fine)

    def report(self) -> dict[str, Any]:
        """The telemetry fields of the trust state (beside version, release, last_error)."""
        return {"state": self.state, "fallback": self.fallback,
                "boot_failed": dict(self.boot_failed),
                "release_state_error": self.release_state_error}  # fmt: skip


#: One event for the service to log: (name, logging level, fields).
Event = tuple[str, int, dict[str, Any]]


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
        min_sequence: int = 0,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.session = session
        self.name = model_name(name)
        self.trusted = trusted
        self.folder = Path(folder) / self.name
        self.installed = InstalledModels(self.folder, self.name)
        self.slot = slot
        self.timeout_s = timeout_s
        self.status = ModelStatus()
        self.poll_s = poll_s
        self.min_sequence = min_sequence
        self.clock = clock
        self.wall_clock = wall_clock
        self.release_state = ReleaseState()
        self._booted = False
        self._last_check: float | None = None
        self._wake = threading.Event()
        self._events: list[Event] = []

    @property
    def accepted(self) -> ModelRelease | None:
        """The newest release record accepted (None: none yet, or the state is corrupt)."""
        return self.release_state.accepted

    def notify(self) -> None:
        """Ask on the next step, whatever ``poll_s`` says (a new manifest was announced)."""
        self._wake.set()

    def take_events(self) -> list[Event]:
        """The events since the last call (a fallback at start, a corrupt release state), for
        the service to log; library code does not log."""
        events, self._events = self._events, []
        return events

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
            update = self._check()
        except VISCError as err:  # anything else the network brought: refused, model kept
            update = self._refused(None, err)
        self._update_state()
        return update

    def _check(self) -> ModelUpdate:
        try:
            offer = self.fetch_offer()
        except NotFoundError as err:
            return ModelUpdate("none", error=str(err), cause=type(err))
        except (RefusedError, InvalidInputError) as err:  # forged, untrusted or malformed
            return self._refused(None, err)
        except VISCError as err:
            return self._failed(None, err)
        manifest, release = offer.manifest, offer.release
        version = manifest.version
        try:  # a replay, a downgrade or an expired record: refused, asked again next poll
            self._check_release_state()
            check_fresh(release, self.accepted, self.wall_clock(), self.min_sequence)
        except RefusedError as err:
            return self._refused(None, err, version)
        running = self.slot.current
        if running is not None and running.version == version:
            try:
                self.accept(release)
            except SpoolError as err:
                return self._failed(version, err)
            self.status.last_error = ""
            return ModelUpdate("current", version)
        if version in self.status.refused:
            return ModelUpdate("refused", version, self.status.refused[version])
        try:
            weights = self.fetch_weights(manifest)
            self.install(manifest, weights, release)
        except ModelLoadError as err:  # this version cannot run here: never fetched again
            return self._refused(version, err)
        except (ArtifactIntegrityError, RefusedError) as err:  # corrupted on the way: retried
            return self._refused(None, err, version)
        except VISCError as err:
            return self._failed(version, err)
        self.status.updates += 1
        self.status.last_error = ""
        return ModelUpdate("updated", version)

    def _refused(
        self, remember: str | None, err: VISCError, version: str | None = None
    ) -> ModelUpdate:
        """Refuse (the running model stays); ``remember`` a version never to fetch again."""
        self.status.last_error = str(err)
        if remember is not None:
            self.status.refused[remember] = str(err)
        return ModelUpdate("refused", remember or version, str(err), type(err))

    def _failed(self, version: str | None, err: VISCError) -> ModelUpdate:
        self.status.last_error = str(err)
        return ModelUpdate("failed", version, str(err), type(err))

    def _check_release_state(self) -> None:
        """Refuse every release while ``release.json`` is corrupt (read again each time, so a
        repair or an operator's clear takes effect without a restart)."""
        if not self.release_state.corrupt:
            return
        self._read_release_state()
        if self.release_state.corrupt:
            raise ReleaseStateError(
                f"model {self.name}: release state unusable, every release is refused until it "
                f"is repaired or cleared (visc edge model-release --clear): "
                f"{self.release_state.corrupt}"
            )

    def _read_release_state(self) -> ReleaseState:
        state = read_release_state(self.folder, self.name)
        if state.corrupt and state.corrupt != self.status.release_state_error:
            self._events.append(("model_release_state_corrupt", logging.WARNING,
                                 {"model": self.name, "error": state.corrupt}))  # fmt: skip
        self.release_state = state
        self.status.release_state_error = state.corrupt
        self.status.sequence = state.sequence
        self._update_state()
        return state

    def _update_state(self) -> None:
        status, current = self.status, self.slot.current
        if current is None or current.version != status.fallback:
            status.fallback = None
        if self.release_state.corrupt:
            status.state = "release_state_corrupt"
        elif current is None:
            status.state = "no_model"
        else:
            status.state = "fallback" if status.fallback is not None else "running"

    # --- the pieces -------------------------------------------------------------------------
    def fetch_offer(self) -> ModelOffer:
        """The latest release record and manifest, both verified (a RefusedError if not)."""
        if self.session is None:
            raise UnavailableError(f"model {self.name}: no Zenoh session")
        key = model_manifest_key(self.name)
        offer = ModelOffer.from_json(self._ask(key), f"offer from {key}")
        if offer.release.name != self.name:
            raise ArtifactIntegrityError(f"{key} answered a release of model {offer.release.name}")
        verify_offer(offer, self.trusted)
        return offer

    def _ask(self, key: str) -> bytes:
        """One request's reply payload; a reply that cannot even be decoded is an input error."""
        if self.session is None:
            raise UnavailableError(f"model {self.name}: no Zenoh session")
        # An error reply is decoded by the bounded decoder: one too deep or too large is an
        # input error (shared.transport.rpc), never a RecursionError.
        return request(self.session, key, timeout_s=self.timeout_s).payload

    def accept(self, release: ModelRelease) -> None:
        """Keep ``release`` as the newest accepted (on disk first) if it raises the sequence."""
        self._check_release_state()
        accepted = self.accepted
        if accepted is not None and release.sequence <= accepted.sequence:
            return
        write_release_state(self.folder, release)
        self.release_state = ReleaseState(release)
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
            blob = self._ask(key)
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
        """Write the version to disk, load it, delete what the move withdraws, swap it in, keep
        ``release`` as accepted, then make it ``current`` on disk."""
        loaded = load_network(manifest, weights)  # refuse before touching the disk
        if release is not None:
            self._check_release_state()
        withdrawn = set(self.installed.newer_than(manifest))
        self.installed.write(manifest, weights, release)
        running = self.slot.current
        keep_running = running is not None and running.version not in withdrawn
        keep = {manifest.version, *([running.version] if keep_running and running else [])}
        self.installed.prune(keep)  # withdrawn versions go before the release is accepted
        self.slot.swap(loaded, keep_previous=keep_running)
        if release is not None:
            self.accept(release)
        self.installed.point_current(manifest.version)
        self.status.fallback = None
        self._update_state()
        return loaded

    def load_accepted(self) -> ModelRelease | None:
        """The release record accepted before this start (``release.json``), or None (none, or
        the state is corrupt: then every release is refused until it is repaired or cleared)."""
        return self._read_release_state().accepted

    def load_local(self) -> LoadedModel | None:
        """Load the release state and the version ``current`` names on disk (verified again);
        if it fails, the other installed versions in turn; the model that runs, or None."""
        self.load_accepted()
        failed: dict[str, str] = {}
        try:
            current: str | None = self.installed.current()
        except FileNotFoundError:
            current = None
        except (OSError, VISCError) as err:
            current, failed["current"] = None, str(err)
        candidates = ([current] if current is not None else []) + self.installed.fallbacks(current)
        if current is None and candidates and not failed:  # versions, but none made current
            failed["current"] = f"{self.folder / CURRENT_FILE}: missing"
        for version in candidates:
            try:
                loaded = self.installed.load(version, self.trusted, fallback=version != current,
                                             minimum=self.min_sequence)  # fmt: skip
            except (OSError, VISCError) as err:
                failed[version] = str(err)
                continue
            self.slot.swap(loaded)
            self._booted_with(failed, loaded.version if failed else None)
            return loaded
        self._booted_with(failed, None)
        return None

    def _booted_with(self, failed: dict[str, str], fallback: str | None) -> None:
        """Record the start: what failed and why, what runs (a fallback, or nothing)."""
        self.status.boot_failed = failed
        self.status.fallback = fallback
        if failed:
            problems = "; ".join(f"{v}: {why}" for v, why in failed.items())
            if fallback is not None:
                self.status.last_error = f"installed model unusable, running {fallback}: {problems}"
                self._events.append(("model_fallback", logging.WARNING,
                                     {"model": self.name, "failed": dict(failed),
                                      "running": fallback}))  # fmt: skip
            else:
                self.status.last_error = f"no model can run: installed model unusable: {problems}"
                self._events.append(("model_unusable", logging.ERROR,
                                     {"model": self.name, "failed": dict(failed)}))  # fmt: skip
        self._update_state()
