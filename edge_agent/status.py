"""A vehicle's state as others may read it: the spool's queue, the installed models, the rounds.

:func:`vehicle_status` is the edge's public, read-only view of one spool (``visc edge status``,
whose ``--json`` is :meth:`VehicleStatus.to_json`): each part is read by the module that owns
its files (:mod:`edge_agent.spool`, :mod:`edge_agent.installed`, :mod:`edge_agent.release_state`,
:mod:`edge_agent.fed_answers`), and nothing is written, adopted or locked, so it is safe beside
a running agent. Every file it reads is replaced atomically by the agent, so a read sees the
old record or the new one; a version being installed or pruned meanwhile is left out.

What it reports is what is on disk, not verified again: the agent verifies a version before it
runs it, and ``current`` names the version it swapped in last (written after the swap).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from edge_agent.errors import SpoolError, SpoolMissingError, StatusFormatError
from edge_agent.fed_answers import FED_DIR, FedAnswer, FedAnswers
from edge_agent.installed import MODELS_DIR, InstalledModels
from edge_agent.labelling.records import LabellingCounts, labelling_counts
from edge_agent.release_state import read_release_state
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState
from shared.errors import VISCError
from shared.ids import model_name
from shared.releases import utc_stamp

STATUS_SCHEMA_VERSION: Final = 1


@dataclass(frozen=True)
class SpoolQueue:
    """The spool's logs (oldest first), usage, segments being recorded, files set aside and the
    logs whose state cannot be used (``(log, why)``): what ``visc edge queue`` lists."""

    usage_bytes: int
    logs: tuple[SpoolLogState, ...]
    recording: tuple[str, ...]
    broken: tuple[str, ...]
    problems: tuple[tuple[str, str], ...]


def read_queue(spool: Spool, *, adopt: bool = True) -> SpoolQueue:
    """The queue of ``spool``; ``adopt=False`` writes nothing (see :meth:`Spool.entries`)."""
    problems: list[tuple[str, SpoolError]] = []
    logs = spool.entries(problems, adopt=adopt)
    return SpoolQueue(
        usage_bytes=spool.usage_bytes(),
        logs=tuple(logs),
        recording=tuple(p.name for p in spool.parts()),
        broken=tuple(p.name for p in spool.broken_files()),
        problems=tuple((log, str(err)) for log, err in problems),
    )


class _Record(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class StateCount(_Record):
    """How many logs are in one upload state, and their bytes."""

    logs: int = 0
    bytes: int = 0


class QueueSummary(_Record):
    """The spool in numbers: logs and bytes by upload state, and the disk it uses."""

    usage_bytes: int
    logs: int
    by_state: dict[str, StateCount]
    recording: tuple[str, ...] = ()
    broken: tuple[str, ...] = ()
    scores: dict[str, float] = Field(
        default_factory=dict,
        description="each pending log's upload score (edge_agent.uncertainty), highest first; "
        "logs not scored yet are left out",
    )


class InstalledVersion(_Record):
    """One installed version as its stored manifest and release record give it."""

    version: str
    sha256: str = ""
    size: int = 0
    installed_at: str = ""
    release_sequence: int = 0
    error: str = ""


class InstalledModel(_Record):
    """One model on the vehicle: the version it runs, its accepted release, what is installed."""

    name: str
    current: str | None = None
    current_error: str = ""
    release_sequence: int = 0
    release_version: str | None = None
    release_corrupt: str = ""
    versions: tuple[InstalledVersion, ...] = ()


class RoundAnswer(_Record):
    """What the vehicle did in one federated round (from its recorded answer)."""

    round: str
    model: str
    base_version: str
    status: str
    steps: int = 0
    n_pairs: int = 0
    loss_before: float | None = None
    loss_after: float | None = None
    delta_norm: float | None = None
    train_s: float | None = None
    size: int = 0
    object_key: str | None = None
    error: str = ""
    updated_at: str = ""
    objective: str = Field("self", description="what the vehicle trained with (additive)")

    @classmethod
    def of(cls, answer: FedAnswer) -> RoundAnswer:
        key = (answer.reply or {}).get("object_key")
        return cls(
            **answer.model_dump(include=set(cls.model_fields) - {"object_key"}),
            object_key=key if isinstance(key, str) else None,
        )

    def describe(self) -> str:
        """One line: steps, pairs, the loss (L_self or VISC) before and after, bytes sent and
        where they are stored; or the status and why."""
        if self.status != "sent":
            return f"{self.status}: {self.error}".rstrip(": ")
        before, after = self.loss_before or 0.0, self.loss_after or 0.0
        loss = "L_self" if self.objective == "self" else f"{self.objective.upper()} loss"
        return (
            f"trained {self.steps} steps on {self.n_pairs} pairs in {self.train_s or 0:.1f} s, "
            f"{loss} {before:.4f} -> {after:.4f}, delta norm {self.delta_norm or 0:.4f}; "
            f"sent {self.size} bytes, stored at {self.object_key or '?'}"
        )


class VehicleStatus(_Record):
    """The whole status of one vehicle's spool (schema version 1, ``schema`` in JSON)."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    schema_version: Literal[1] = Field(STATUS_SCHEMA_VERSION, alias="schema")
    vehicle: str
    spool: str
    queue: QueueSummary
    models: tuple[InstalledModel, ...] = ()
    rounds: tuple[RoundAnswer, ...] = ()  # newest first
    problems: tuple[str, ...] = ()
    labelling: LabellingCounts = Field(
        default_factory=LabellingCounts, description="the vehicle's own labelling (additive)"
    )
    uploads: bool = Field(
        True, description="edge.uploads: false is the no-upload fleet mode (additive)"
    )

    def to_json(self) -> str:
        return self.model_dump_json(by_alias=True, indent=1)

    @classmethod
    def from_json(cls, data: str | bytes) -> VehicleStatus:
        """Parse what :meth:`to_json` (``visc edge status --json``) wrote.

        Raises:
            StatusFormatError: not a status of schema version 1.
        """
        try:
            return cls.model_validate_json(data)
        except ValidationError as err:
            raise StatusFormatError(
                f"not a vehicle status of schema {STATUS_SCHEMA_VERSION}: {err}"
            ) from err

    def model(self, name: str) -> InstalledModel | None:
        return next((m for m in self.models if m.name == name), None)


#: What ``visc edge status``, ``queue`` and ``upload`` say in the no-upload fleet mode.
NO_UPLOAD_LINE: Final = (
    "uploads off (edge.uploads = false, the no-upload fleet mode): logs stay on this vehicle "
    "and none is sent"
)


def status_lines(status: VehicleStatus) -> list[str]:
    """The human form of a status: the queue, each model and its versions, each round, and
    the problems."""
    queue = status.queue
    states = ", ".join(f"{n} {c.logs} ({c.bytes} bytes)" for n, c in queue.by_state.items())
    lines = [
        f"vehicle {status.vehicle}, spool {status.spool}: {queue.logs} logs"
        + (f": {states}" if states else "")
        + f"; {queue.usage_bytes} bytes on disk"
        + (f"; recording {len(queue.recording)}" if queue.recording else "")
        + (f"; set aside {len(queue.broken)}" if queue.broken else "")
    ]
    for model in status.models:
        why = f" ({model.current_error})" if model.current_error else ""
        release = (
            f"release {model.release_sequence} accepted ({model.release_version})"
            if model.release_version
            else "no release accepted"
        )
        if model.release_corrupt:
            release = f"release state corrupt: {model.release_corrupt}"
        lines.append(f"model {model.name}: current {model.current or 'none'}{why}; {release}")
        for v in model.versions:
            release_seq = v.release_sequence or "none"
            what = v.error or (
                f"sha256 {v.sha256[:12]}, {v.size} bytes, installed {v.installed_at}, "
                f"release {release_seq}"
            )
            lines.append(f"  {v.version}: {what}")
    for log, score in queue.scores.items():
        lines.append(f"score {score:.3f}: {log}")
    for a in status.rounds:
        lines.append(f"round {a.round} ({a.model} {a.base_version}): {a.describe()}")
    lab = status.labelling
    if lab.records:  # a vehicle that never labelled shows no line
        lines.append(
            f"labelling: {lab.labelled} labelled, {lab.pending} pending, {lab.failed} failed"
            + (f", {lab.labelling} in progress" if lab.labelling else "")
            + f"; {lab.pairs} pairs, {lab.shard_bytes} bytes of shards"
        )
        lines += [f"  label failed: {log}: {why}" for log, why in lab.failures.items()]
    if not status.uploads:
        lines.append(NO_UPLOAD_LINE)
    return lines + [f"problem: {problem}" for problem in status.problems]


def vehicle_status(
    spool: Path, vehicle: str, model: str | None = None, *, uploads: bool = True
) -> VehicleStatus:
    """The status of the spool at ``spool`` (all models, or only ``model``); ``uploads`` is the
    vehicle's ``edge.uploads`` (a setting, not in the spool).

    Raises:
        SpoolMissingError: there is no such folder.
    """
    root = Path(spool)
    if not root.is_dir():
        raise SpoolMissingError(f"{root}: no spool folder here")
    # chunk_size only matters for adopting a log, which a reader never does
    view = Spool(root, vehicle, 1, create=False)
    queue = read_queue(view, adopt=False)
    problems = [f"{log}: {why}" for log, why in queue.problems]
    names = [model_name(model)] if model is not None else _model_names(root / MODELS_DIR)
    models = tuple(_installed(root / MODELS_DIR / name, name) for name in names)
    rounds = _rounds(FedAnswers(root / FED_DIR), model, problems)
    return VehicleStatus(
        vehicle=vehicle,
        spool=str(root),
        queue=_summary(queue),
        models=models,
        rounds=rounds,
        problems=tuple(problems),
        labelling=labelling_counts(view),
        uploads=uploads,
    )


def _summary(queue: SpoolQueue) -> QueueSummary:
    counts: dict[str, StateCount] = {}
    for log in queue.logs:
        seen = counts.get(log.state, StateCount())
        counts[log.state] = StateCount(logs=seen.logs + 1, bytes=seen.bytes + log.size)
    return QueueSummary(
        usage_bytes=queue.usage_bytes,
        logs=len(queue.logs),
        by_state=dict(sorted(counts.items())),
        recording=queue.recording,
        broken=queue.broken,
        scores=_scores(queue.logs),
    )


def _scores(logs: tuple[SpoolLogState, ...]) -> dict[str, float]:
    """The pending logs' upload scores, highest first (rounded for reading)."""
    scored = [(s.score, s.log) for s in logs if s.pending and s.score is not None]
    return {log: round(score, 4) for score, log in sorted(scored, key=lambda x: (-x[0], x[1]))}


def _model_names(folder: Path) -> list[str]:
    try:
        paths = [p for p in folder.iterdir() if p.is_dir()]
    except FileNotFoundError:
        return []
    names = []
    for path in paths:
        try:
            names.append(model_name(path.name))
        except VISCError:
            continue
    return sorted(names)


def _installed(folder: Path, name: str) -> InstalledModel:
    installed = InstalledModels(folder, name)
    current: str | None = None
    current_error = ""
    try:
        current = installed.current()
    except FileNotFoundError:
        pass
    except (OSError, VISCError) as err:
        current_error = str(err)
    versions = []
    for version in installed.versions():
        try:
            manifest = installed.manifest(version)
            made_ns = installed.installed_ns(version)
        except FileNotFoundError:
            continue  # being installed (the manifest is written last) or pruned meanwhile
        except (OSError, VISCError) as err:
            versions.append(InstalledVersion(version=version, error=str(err)))
            continue
        versions.append(
            InstalledVersion(
                version=version,
                sha256=manifest.weights.sha256,
                size=manifest.weights.size,
                installed_at=utc_stamp(made_ns / 1e9),
                release_sequence=installed.sequence(version),
            )
        )
    state = read_release_state(folder, name)
    return InstalledModel(
        name=name,
        current=current,
        current_error=current_error,
        release_sequence=state.sequence,
        release_version=state.accepted.version if state.accepted is not None else None,
        release_corrupt=state.corrupt,
        versions=tuple(versions),
    )


def _rounds(answers: FedAnswers, model: str | None, problems: list[str]) -> tuple[RoundAnswer, ...]:
    found = []
    try:
        rounds = answers.rounds()
    except SpoolError as err:
        problems.append(str(err))
        rounds = []
    for round_id in rounds:
        try:
            answer = answers.get(round_id)
        except SpoolError as err:
            problems.append(str(err))
            continue
        if answer is not None and (model is None or answer.model == model):
            found.append(RoundAnswer.of(answer))
    return tuple(sorted(found, key=lambda a: (a.updated_at, a.round), reverse=True))
