"""One fleet round: select, split, check for new data, cache, train, score, gate, publish.

A round trains on every stored log with label shards of the configured labeler version except
the held-out split (:mod:`trainer.fleet.split`), from the promoted model's weights or from
scratch, then scores the candidate and the promoted model on the held-out logs with the same
function (:mod:`trainer.fleet.scoring`) and publishes through :func:`trainer.publishing.publish`
(sign, store, register, gate, release).

The gate compares ``fleet_index``: the first fleet model's index is 1.0, and a candidate's is
the promoted model's index times the ratio of their held-out losses on this round's split. So
the existing gate (candidate against the promoted model's recorded figure) decides exactly on
the like-for-like ratio, though the held-out split grows from round to round. A promoted
model without an index (promoted by a federated round or ``visc model publish``) starts the
index again: it counts as 1.0 for this comparison (:func:`publish`'s ``baseline_metrics``).

A round is skipped, with its reason, when the fleet is too small or too little new data was
labelled since the newest promoted or rejected fleet model's data (its manifest's
``training.fleet.labelled_through``): the same data would give the same weights.

Under ``torchrun`` (several GPUs on one node) rank 0 prepares the round, every rank trains
(distributed data parallel, :func:`trainer.training.train`), and rank 0 scores and publishes;
every rank returns rank 0's result.
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, TextIO

import torch
import torch.distributed as dist

from radarflow.losses import LossConfig
from radarflow.model import ModelConfig
from shared.catalog import Catalog, ModelRecord, ModelState
from shared.labels import shard_path
from shared.store import ObjectStore
from trainer.data import find_logs
from trainer.fleet.cache import ObjectCache
from trainer.fleet.errors import FleetError
from trainer.fleet.scoring import holdout_loss, promoted_model, warm_start
from trainer.fleet.selection import FleetLog, new_since, select_fleet
from trainer.fleet.settings import FleetSection
from trainer.fleet.split import FleetSplit, assign
from trainer.publishing import GateRule, ModelGateError, PublishResult, publish
from trainer.training import TrainConfig, load_model, model_config_for, train
from trainer.training.process_group import join_process_group

Outcome = Literal["promoted", "unchanged", "rejected", "skipped"]
Progress = Callable[[str, Mapping[str, Any]], None]
GATE_METRIC = "fleet_index"


@dataclass(frozen=True)
class FleetResult:
    """A round's outcome, a one-line message, a JSON-ready summary, and the publish result."""

    round_id: str
    outcome: Outcome
    message: str
    summary: Mapping[str, Any] = field(default_factory=dict)
    published: PublishResult | None = None


@dataclass(frozen=True)
class FleetJob:
    """A prepared round: its split, training configuration and folders."""

    round_id: str
    split: FleetSplit
    config: TrainConfig
    model_config: ModelConfig
    holdout_dir: Path
    baseline: ModelRecord | None
    summary: Mapping[str, Any]


def new_round_id(now_s: float) -> str:
    """``fleet-YYYYMMDDTHHMMSS``: sortable, one per second."""
    return "fleet-" + datetime.fromtimestamp(now_s, UTC).strftime("%Y%m%dT%H%M%S")


def labelled_through(record: ModelRecord) -> float:
    """Until when the data of a model's training was labelled (its creation if not a fleet
    model)."""
    fleet = (record.manifest.get("training") or {}).get("fleet") or {}
    value = fleet.get("labelled_through")
    return float(value) if isinstance(value, int | float) else record.created_at


class FleetRunner:
    """Runs fleet rounds of one model on a catalog and a store."""

    def __init__(
        self,
        catalog: Catalog,
        store: ObjectStore,
        *,
        model: str,
        private_key: bytes,
        settings: FleetSection,
        work_dir: Path,
        ttl_s: float | None = None,
        progress: Progress | None = None,
        now: Callable[[], float] = time.time,
        stream: TextIO | None = None,
        extra_metrics: Callable[[Path], Mapping[str, Any]] | None = None,
    ) -> None:
        """``work_dir`` holds the cache (``cache/``) and each round's folder (``rounds/ID``).

        ``extra_metrics`` gives more figures of the candidate's run folder to record beside the
        fleet's (e.g. the harness's ``epe_m`` on drives with truth, so that a later federated
        round, whose gate reads ``epe_m``, has a baseline); they do not decide this gate.
        """
        self.catalog, self.store, self.model = catalog, store, model
        self.private_key, self.settings = private_key, settings
        self.work_dir = Path(work_dir)
        self.ttl_s, self.now = ttl_s, now
        self.progress = progress or (lambda _name, _fields: None)
        self.stream = stream or sys.stdout
        self.loss_config = LossConfig()
        self.extra_metrics = extra_metrics

    def run(self, round_id: str | None = None) -> FleetResult:
        """Run one round (see the module docstring)."""
        distributed = join_process_group(self._device() == "cuda")
        master = not distributed or dist.get_rank() == 0
        rid = round_id or new_round_id(self.now())
        prepared: FleetJob | FleetResult | str | None = None
        if master:
            try:
                prepared = self.prepare(rid)
            except Exception as err:
                _share(f"rank 0 failed to prepare round {rid}: {err}", distributed)
                raise
        prepared = _share(prepared, distributed)
        if isinstance(prepared, str):
            raise FleetError(prepared)
        if isinstance(prepared, FleetResult):
            return prepared
        if prepared is None:  # pragma: no cover - rank 0 always shares something
            raise FleetError(f"round {rid}: nothing prepared")
        train(prepared.config, prepared.model_config, self.loss_config, self.stream)
        result: FleetResult | str | None = None
        if master:
            try:
                result = self.finish(prepared)
            except Exception as err:
                _share(f"rank 0 failed to finish round {rid}: {err}", distributed)
                raise
        shared = _share(dataclasses.replace(result, published=None) if distributed and
                        isinstance(result, FleetResult) else result, distributed)  # fmt: skip
        if isinstance(shared, str):
            raise FleetError(shared)
        if master and isinstance(result, FleetResult):
            return result
        if not isinstance(shared, FleetResult):  # pragma: no cover
            raise FleetError(f"round {rid}: no result from rank 0")
        return shared

    # -- preparing ----------------------------------------------------------------------------

    def prepare(self, rid: str) -> FleetJob | FleetResult:
        """Select and split the fleet, decide whether to skip, fetch the data, set up the run."""
        s = self.settings
        logs = select_fleet(self.catalog, s.labeler_version)
        split = assign(self.catalog, logs, s.holdout_fraction)
        baseline = self.catalog.latest_promoted(self.model)
        since = self._since()
        new = new_since(split.train, since)
        summary: dict[str, Any] = {
            "round": rid, "model": self.model, "labeler_version": s.labeler_version,
            "logs": len(logs), "train_logs": len(split.train),
            "holdout_logs": len(split.holdout), "holdout_split": split.holdout_digest,
            "new_logs": len(new), "new_seconds": round(sum(f.duration_s for f in new), 3),
            "baseline": baseline.version if baseline else None, "start": s.start,
        }  # fmt: skip
        self.progress("fleet_round_started", summary)
        reason = self._skip_reason(split, new, baseline, since)
        if reason is not None:
            summary["reason"] = reason
            self.progress("fleet_round_skipped", summary)
            return FleetResult(rid, "skipped", f"round {rid} skipped: {reason}", summary)
        folder = self.work_dir / "rounds" / rid
        if folder.exists():
            shutil.rmtree(folder)  # a round cut short before: start it again
        cache = ObjectCache(self.work_dir / "cache", self.store, s.cache_max_bytes)
        try:
            self._link(cache, split.train, folder / "train")
            self._link(cache, split.holdout, folder / "holdout")
        finally:
            cache.release()
        summary["fetched"] = cache.fetched
        config, model_config = self._config(folder, baseline)
        summary["labelled_through"] = max(f.labelled_at for f in split.train)
        return FleetJob(rid, split, config, model_config, folder / "holdout", baseline, summary)

    def _since(self) -> float | None:
        tried = [r for r in self.catalog.list_models(self.model)
                 if r.state in (ModelState.PROMOTED, ModelState.REJECTED)]  # fmt: skip
        return max((labelled_through(r) for r in tried), default=None)

    def _skip_reason(
        self,
        split: FleetSplit,
        new: Sequence[FleetLog],
        baseline: ModelRecord | None,
        since: float | None,
    ) -> str | None:
        s = self.settings
        if len(split.train) < s.min_train_logs or len(split.holdout) < s.min_holdout_logs:
            return (
                f"the fleet is too small: {len(split.train)} training and {len(split.holdout)} "
                f"held-out logs with {s.labeler_version} labels (need {s.min_train_logs} and "
                f"{s.min_holdout_logs})"
            )
        seconds = sum(f.duration_s for f in new)
        if since is not None and (len(new) < s.min_new_logs or seconds < s.min_new_seconds):
            what = f"model {baseline.version}" if baseline is not None else "the last candidate"
            return (
                f"too little new data since {what}: {len(new)} new training logs, "
                f"{seconds:.1f} drive-seconds (need {s.min_new_logs} and {s.min_new_seconds:g})"
            )
        return None

    def _link(self, cache: ObjectCache, logs: Sequence[FleetLog], folder: Path) -> None:
        """``folder/V/L.mcap`` and ``L.labels.npz`` as links to the cached files."""
        for f in logs:
            mcap = folder / f.vehicle_id / f"{f.log_id}.mcap"
            mcap.parent.mkdir(parents=True, exist_ok=True)
            mcap.symlink_to(cache.get(f.log_key, f.log_sha256))
            shard_path(mcap).symlink_to(cache.get(f.labels_key))

    def _config(
        self, folder: Path, baseline: ModelRecord | None
    ) -> tuple[TrainConfig, ModelConfig]:
        s = self.settings
        warm = s.start == "promoted" and baseline is not None
        stopping = {k: getattr(s, k) for k in ("max_steps", "min_steps") if getattr(s, k)
                    is not None}  # fmt: skip
        config = TrainConfig(
            data=str(folder / "train"), supervision="visc", out=str(folder / "run"),
            steps=s.steps, batch_size=s.batch_size, lr=s.lr, seed=s.seed,
            max_points=s.max_points, device=s.device, resume=warm,
            **({} if s.steps is not None else stopping),
        )  # fmt: skip
        if not warm or baseline is None:
            return config, model_config_for()  # a new model: visc train flow's default (refined)
        model = promoted_model(self.store, baseline)
        model_config = model.config
        warm_start(model, model_config, config, self.loss_config)
        return config, model_config

    def _device(self) -> str:
        choice = self.settings.device
        return "cuda" if choice == "cuda" or (choice == "auto" and torch.cuda.is_available()) \
            else "cpu"  # fmt: skip

    # -- finishing ----------------------------------------------------------------------------

    def finish(self, job: FleetJob) -> FleetResult:
        """Score the candidate and the promoted model on the held-out logs, gate and publish."""
        s, rid = self.settings, job.round_id
        holdout = find_logs(job.holdout_dir)
        candidate, _ = load_model(job.config.out, "best")
        score = {"batch_size": s.batch_size, "max_points": s.max_points,
                 "device": self._device(), "loss_config": self.loss_config}  # fmt: skip
        loss, pairs = holdout_loss(candidate, holdout, **score)  # type: ignore[arg-type]
        metrics: dict[str, Any] = {
            GATE_METRIC: 1.0, "fleet_loss": loss, "fleet_holdout_pairs": pairs,
            "fleet_holdout_logs": len(holdout), "fleet_holdout_split": job.split.holdout_digest,
            "fleet_train_logs": len(job.split.train),
        }  # fmt: skip
        baseline_index: dict[str, float] = {}
        if job.baseline is not None:
            base = promoted_model(self.store, job.baseline)
            base_loss, _ = holdout_loss(base, holdout, **score)  # type: ignore[arg-type]
            ratio = loss / base_loss if base_loss > 0 else (1.0 if loss == 0 else float("inf"))
            index = job.baseline.metrics.get(GATE_METRIC)
            if index is None:  # promoted by another path (a federated round, `model publish`)
                index, baseline_index = 1.0, {GATE_METRIC: 1.0}  # the index starts again
            metrics[GATE_METRIC] = float(index) * ratio
            metrics |= {"fleet_baseline_loss": base_loss,
                        "fleet_baseline_version": job.baseline.version}  # fmt: skip
        if self.extra_metrics is not None:
            metrics = {**self.extra_metrics(Path(job.config.out)), **metrics}
        summary = {**job.summary, "metrics": metrics}
        self.progress("fleet_round_scored", {"round": rid, **metrics})
        fleet = {k: job.summary[k] for k in ("round", "train_logs", "holdout_logs",
                 "holdout_split", "labelled_through", "start", "baseline")}  # fmt: skip
        try:
            result = publish(
                Path(job.config.out), name=self.model, private_key=self.private_key,
                store=self.store, catalog=self.catalog, metrics=metrics,
                rule=GateRule(GATE_METRIC, s.max_regression),
                training={"eval_data": f"fleet held-out split {job.split.holdout_digest}",
                          "fleet": fleet},
                ttl_s=self.ttl_s, now=self.now, baseline_metrics=baseline_index,
            )  # fmt: skip
        except ModelGateError as err:
            summary["reason"] = str(err)
            self.progress("fleet_round_rejected", {"round": rid, "reason": str(err)})
            return FleetResult(rid, "rejected", f"round {rid}: {err}", summary)
        record = result.record
        outcome: Outcome = "promoted" if result.created else "unchanged"
        summary |= {"candidate": record.version, "state": record.state.value,
                    "release": result.release.sequence if result.release else None}  # fmt: skip
        against = (
            f" against {metrics['fleet_baseline_loss']:.4f} of {job.baseline.version}"
            if job.baseline is not None
            else ""
        )
        again = "" if result.created else " (these weights were published already)"
        message = (
            f"round {rid}: {len(job.split.train)} training logs -> model {record.name} "
            f"{record.version} {record.state.value}, held-out loss {loss:.4f}{against}{again}"
        )
        self.progress("fleet_round_" + outcome, {"round": rid, "candidate": record.version})
        return FleetResult(rid, outcome, message, summary, result)


def _share(value: Any, distributed: bool) -> Any:
    """``value`` of rank 0 on every rank (itself when not distributed)."""
    if not distributed:
        return value
    box = [value]
    dist.broadcast_object_list(box, src=0)
    return box[0]
