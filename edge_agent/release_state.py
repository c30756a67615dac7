"""A vehicle's release state for one model: the newest release record it accepted.

``models/{name}/release.json`` holds that record (written atomically). It is what makes the
vehicle refuse older records, so losing it would reopen the downgrade window: a file that is
there but cannot be read (torn, altered, another model's, too large) is *corrupt*, and the model
client then refuses every release until it is repaired (the file becomes readable again) or an
operator clears it (:func:`clear_release_state`, ``visc edge model-release --clear``), which
moves it aside as ``release.json.corrupt-<ns>`` for a look. After a clear the vehicle is where
it was on its first boot: it accepts the next validly signed record at or above its provisioned
minimum (``edge.model_min_release``).

The record's signature is not checked again here: it was verified before it was written, and a
key since withdrawn must not lower the sequence.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from edge_agent.errors import SpoolError
from edge_agent.state import write_atomic
from shared.errors import InvalidInputError
from shared.files import fsync_dir
from shared.releases import MAX_RECORD_BYTES, RELEASE_FILE, ModelRelease, ReleaseStateError

CORRUPT_SUFFIX = ".corrupt-"


@dataclass(frozen=True)
class ReleaseState:
    """The accepted record (None: none yet), or why the state file is unusable."""

    accepted: ModelRelease | None = None
    corrupt: str = ""

    @property
    def sequence(self) -> int:
        return self.accepted.sequence if self.accepted is not None else 0


def read_release_state(folder: Path, name: str) -> ReleaseState:
    """The release state in ``folder`` (``models/{name}``); never raises for a bad file."""
    path = folder / RELEASE_FILE
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_RECORD_BYTES + 1)
    except FileNotFoundError:
        return ReleaseState()
    except OSError as err:
        return ReleaseState(corrupt=f"{path}: cannot be read: {err}")
    try:
        release = ModelRelease.from_json(data, str(path))
    except InvalidInputError as err:
        return ReleaseState(corrupt=str(err))
    if release.name != name:
        return ReleaseState(corrupt=f"{path}: a release of model {release.name}, not {name}")
    return ReleaseState(release)


def write_release_state(folder: Path, release: ModelRelease) -> None:
    """Keep ``release`` as the accepted record (atomically and durably)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SpoolError(f"{folder}: cannot create the model folder: {err}") from err
    write_atomic(folder / RELEASE_FILE, release.to_json())


def clear_release_state(folder: Path, name: str, clock_ns: int | None = None) -> Path:
    """Move a corrupt release state aside; returns where it went.

    Raises:
        ReleaseStateError: there is no state, or it is readable (clearing it would reopen the
            downgrade window for nothing).
        SpoolError: it cannot be moved.
    """
    path = folder / RELEASE_FILE
    state = read_release_state(folder, name)
    if not state.corrupt:
        held = "no release state" if state.accepted is None else (
            f"release {state.sequence} ({state.accepted.version}), readable"
        )  # fmt: skip
        raise ReleaseStateError(f"{path}: {held}; only a corrupt release state is cleared")
    aside = path.with_name(f"{RELEASE_FILE}{CORRUPT_SUFFIX}{clock_ns or time.time_ns()}")
    try:
        path.rename(aside)
        fsync_dir(folder)
    except OSError as err:
        raise SpoolError(f"{path}: cannot move it aside to {aside}: {err}") from err
    return aside
