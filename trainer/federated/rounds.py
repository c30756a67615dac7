"""One federated round, start to finish, on the latest promoted model.

:meth:`RoundRunner.run` signs a :class:`shared.federated.RoundSpec` (the operator's model
signing key, so vehicles verify it with the keys they trust for releases), opens the round in
the catalog with the spec in its summary (ingest reads the rules there), serves the spec on
``visc/v1/fed/{model}/round`` and waits until ``min_updates`` vehicles have sent an update or
``closes_at`` comes. Then it stops serving and either

* closes the round as **abandoned** (too few updates, or too few that pass the checks again,
  or the runner was stopped), publishing nothing; or
* marks it **aggregated** (from then on ingest refuses updates to it), aggregates the updates
  (:func:`trainer.federated.aggregate.aggregate` by the rules' :class:`AggregationRule`: bad
  or stale updates refused, norm and direction screens, clipping, the combiner; pairs capped at
  the spec's ``max_pairs``), takes the server step (:mod:`trainer.federated.momentum`: the
  averaged delta times ``server_lr``, 1.5, on a base that is a round's aggregate, times
  ``first_server_lr``, 1, on any other; momentum off by default), writes the result as a
  checkpoint of the base model's architecture, scores it (``evaluate``), and hands it to
  :func:`trainer.publishing.publish`: gate against the latest promoted (:data:`ROUND_GATE`: EPE
  1 % better, AccR and mIoU not 0.01 worse), write-once store, signed manifest, release
  record. The round is closed with the outcome: ``promoted``, ``rejected`` (the gate said no),
  ``unchanged`` (these weights were published already) or ``failed``; its summary names every
  update refused or clipped, with the reason.
"""

from __future__ import annotations

import dataclasses
import secrets
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import torch
import zenoh

from radarflow.model import ModelConfig, build_model
from shared.catalog import Catalog, RoundBusyError, RoundState
from shared.federated import (
    DEFAULT_MAX_PAIRS,
    Objective,
    RoundSpec,
    RoundSpecError,
    load_update,
    sign_round,
)
from shared.releases import ModelManifest, parse_stamp, utc_stamp
from shared.store import ObjectStore, model_key, model_manifest_key
from shared.transport.keys import fed_round_key
from shared.transport.rpc import serve
from trainer.federated.aggregate import AggregateSummary, aggregate, load_updates
from trainer.federated.errors import (
    AggregationError,
    NoBaseModelError,
    RoundInProgressError,
    RoundRulesError,
)
from trainer.federated.momentum import (
    MomentumStep,
    ServerMomentum,
    apply_momentum,
    previous_momentum,
    round_of,
    save_momentum,
)
from trainer.federated.robust import MIN_COSINE, AggregationRule, Combiner
from trainer.publishing import (
    GateRule,
    MetricGuard,
    ModelGateError,
    PublishResult,
    json_safe,
    publish,
)
from trainer.training import save_checkpoint

Outcome = Literal["promoted", "rejected", "unchanged", "abandoned", "failed"]
#: How often the runner looks at the catalog while a round is open.
POLL_S: Final = 0.5
#: How far AccR and mIoU (shares in [0, 1]) may fall against the promoted model in a round:
#: one point in a hundred. Not tuned: for scale, a random step of a round's size moved held-out
#: mIoU by 0.001 and the one radar-only round that passed EPE's gate lost 0.018 mIoU
#: (BENCHMARKS.md, "Federated rounds").
ROUND_MAX_ACCR_DROP: Final = 0.01
ROUND_MAX_MIOU_DROP: Final = 0.01
#: The gate a round's candidate must pass unless told otherwise: 1 % better EPE than the promoted
#: model, and AccR and mIoU no more than the margins above worse. A radar-only round moves a
#: pseudo-label-trained model by about 0.3 % when it does not help (a random step of the same
#: size does as much), while hurting other metrics (BENCHMARKS.md, "Federated rounds: effect on
#: held-out accuracy").
ROUND_GATE: Final = GateRule(
    "epe_m",
    -0.01,
    guards=(MetricGuard("acc_r", ROUND_MAX_ACCR_DROP), MetricGuard("miou", ROUND_MAX_MIOU_DROP)),
)

#: How long past ``closes_at`` an open round counts as its runner's (it is about to aggregate
#: or abandon it) before another runner may close it as left behind.
OPEN_GRACE_S: Final = 60.0
#: How long after its intake closed an aggregated round counts as being evaluated and published
#: by its runner before another runner may close it as left behind.
AGGREGATED_GRACE_S: Final = 3600.0

Progress = Callable[[str, Mapping[str, Any]], None]
Evaluate = Callable[[Path], Mapping[str, Any]]


@dataclass(frozen=True)
class RoundRules:
    """What a round asks of the vehicles, what it needs to be aggregated, and how it aggregates
    (:class:`AggregationRule`'s fields, :class:`ServerMomentum`'s as ``momentum_beta`` and
    ``server_lr``, or ``first_server_lr`` on a base that is not a round's aggregate)."""

    min_updates: int = 2
    duration_s: float = 600.0
    #: Each vehicle's local recipe trains as `visc train flow` does at its defaults (lr 1e-3,
    #: batch 8, every pair up to max_pairs) for about four local epochs of a 20 s drive. Chosen
    #: on the validation drives of bench/bench_fed_visc.py (BENCHMARKS.md, "Federated VISC",
    #: 2026-12-21): 100 steps beat 200 at the same compute, and the recipe beat 50 steps at lr
    #: 1e-4 with batch 4 by far (validation EPE 0.059 against 0.147-0.151).
    local_steps: int = 100
    learning_rate: float = 1e-3
    batch_pairs: int = 8
    min_pairs: int = 16
    max_delta_norm: float = 10.0
    max_pairs: int = DEFAULT_MAX_PAIRS
    outlier_factor: float = 3.0
    combiner: Combiner = "mean"
    trim_fraction: float = 0.25
    clip_norm: float = 0.0
    clip_factor: float = 0.0
    #: The direction screen (robust.MIN_COSINE): chosen on the benches' honest rounds.
    min_cosine: float = MIN_COSINE
    momentum_beta: float = 0.0
    #: The server learning rate of a round on a round's aggregate, and of a round on any other
    #: base (the first after central training: its step carries the domain shift, and a rate
    #: above 1 overshoots it). FedAvg's step (1) with the local recipe above: every one of 10
    #: rounds promoted on validation (1.5 had been chosen for the earlier, 10x smaller recipe).
    server_lr: float = 1.0
    first_server_lr: float = 1.0
    #: What the vehicles train with ("self": radar-only L_self; "visc": the VISC objective on
    #: their own label shards) and FedProx's mu (0 = off); both signed in the spec.
    objective: Objective = "self"
    proximal_mu: float = 0.0

    def __post_init__(self) -> None:
        n = self.min_updates
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise RoundRulesError(f"min_updates {n!r} must be an integer >= 1")
        if not (isinstance(self.duration_s, int | float) and 1.0 <= self.duration_s < 1e8):
            raise RoundRulesError(f"duration {self.duration_s!r} s must be at least 1 s")
        try:  # the spec's own checks, so the rules and the spec never disagree
            RoundSpec("check", "check", "v0", "0" * 64, utc_stamp(0), utc_stamp(60),
                      self.local_steps, self.learning_rate, self.batch_pairs, self.min_pairs,
                      self.max_delta_norm, self.max_pairs, objective=self.objective,
                      proximal_mu=self.proximal_mu)  # fmt: skip
        except RoundSpecError as err:
            raise RoundRulesError(str(err).replace("round spec 'check': ", "")) from err
        try:
            self.aggregation  # noqa: B018 (its checks)
        except AggregationError as err:
            raise RoundRulesError(str(err)) from err
        self.momentum  # noqa: B018 (its checks raise RoundRulesError)
        self.first_momentum  # noqa: B018

    @property
    def first_momentum(self) -> ServerMomentum:
        """The server step of a round whose base is not a round's aggregate."""
        return ServerMomentum(self.momentum_beta, self.first_server_lr)

    @property
    def aggregation(self) -> AggregationRule:
        """How the round's updates are combined."""
        return AggregationRule(
            combiner=self.combiner, trim_fraction=self.trim_fraction, clip_norm=self.clip_norm,
            clip_factor=self.clip_factor, outlier_factor=self.outlier_factor,
            min_cosine=self.min_cosine,
        )  # fmt: skip

    @property
    def momentum(self) -> ServerMomentum:
        """The server step of a round on a round's aggregate (momentum off by default)."""
        return ServerMomentum(self.momentum_beta, self.server_lr)


@dataclass(frozen=True)
class RoundResult:
    """How a round ended: its spec, outcome, message, aggregate and publish result."""

    spec: RoundSpec
    outcome: Outcome
    message: str
    aggregate: AggregateSummary | None = None
    published: PublishResult | None = None
    summary: Mapping[str, Any] = field(default_factory=dict)


def new_round_id(now_s: float) -> str:
    """``r-YYYYMMDDTHHMMSS-<8 random hex>``: sortable, unique across runners."""
    stamp = datetime.fromtimestamp(now_s, UTC).strftime("%Y%m%dT%H%M%S")
    return f"r-{stamp}-{secrets.token_hex(4)}"


class RoundRunner:
    """Runs federated rounds of one model: open, serve, wait, aggregate, publish, close."""

    def __init__(
        self,
        session: zenoh.Session,
        store: ObjectStore,
        catalog: Catalog,
        *,
        model: str,
        private_key: bytes,
        rules: RoundRules,
        evaluate: Evaluate,
        work_dir: Path,
        gate: GateRule | None = None,
        eval_data: str = "",
        ttl_s: float | None = None,
        stop: threading.Event | None = None,
        progress: Progress | None = None,
        now: Callable[[], float] = time.time,
        poll_s: float = POLL_S,
        open_grace_s: float = OPEN_GRACE_S,
        aggregated_grace_s: float = AGGREGATED_GRACE_S,
    ) -> None:
        self.session = session
        self.store = store
        self.catalog = catalog
        self.model = model
        self.private_key = private_key
        self.rules = rules
        self.evaluate = evaluate
        self.work_dir = Path(work_dir)
        self.gate = gate or ROUND_GATE
        self.eval_data = eval_data
        self.ttl_s = ttl_s
        self.stop = stop or threading.Event()
        self.progress = progress or (lambda _name, _fields: None)
        self.now = now
        self.poll_s = poll_s
        self.grace_s = {RoundState.OPEN: open_grace_s, RoundState.AGGREGATED: aggregated_grace_s}

    # -- the round ----------------------------------------------------------------------------

    def open(self, round_id: str | None = None) -> tuple[RoundSpec, dict[str, np.ndarray]]:
        """Sign the spec on the latest promoted model and open the round with it.

        Raises:
            NoBaseModelError: nothing promoted yet.
            RoundInProgressError: another round of the model is open or aggregating and its
                ``closes_at`` has not passed (one round per model: one spec on the round key),
                or another runner opened one between this runner's check and its open (the
                catalog allows one open round per model).
        """
        self.sweep()
        base = self.catalog.latest_promoted(self.model)
        if base is None:
            raise NoBaseModelError(
                f"model {self.model} has no promoted version to run a round on; publish one "
                "first (visc model publish)"
            )
        weights = load_update(self.store.get_bytes(model_key(base.name, base.version)),
                              f"base model {base.name} {base.version}")  # fmt: skip
        now = self.now()
        rules = self.rules
        spec = sign_round(
            RoundSpec(
                round_id=round_id or new_round_id(now),
                model_name=self.model,
                base_version=base.version,
                base_sha256=base.sha256,
                created_at=utc_stamp(now),
                closes_at=utc_stamp(now + max(rules.duration_s, 1.0)),
                local_steps=rules.local_steps,
                learning_rate=rules.learning_rate,
                batch_pairs=rules.batch_pairs,
                min_pairs=rules.min_pairs,
                max_delta_norm=rules.max_delta_norm,
                max_pairs=rules.max_pairs,
                objective=rules.objective,
                proximal_mu=rules.proximal_mu,
            ),
            self.private_key,
        )
        try:
            self.catalog.open_round(self.model, base.version, spec.round_id,
                                    summary={"spec": spec.to_dict()})  # fmt: skip
        except RoundBusyError as err:  # another runner opened one since the sweep
            raise RoundInProgressError(f"model {self.model}: {err}") from err
        self.progress("fed_round_opened", {
            "round": spec.round_id, "model": self.model, "base": base.version,
            "closes_at": spec.closes_at, "min_updates": rules.min_updates,
        })  # fmt: skip
        return spec, weights

    def sweep(self) -> list[str]:
        """Close the model's rounds that a stopped runner left behind.

        An open round is left behind ``open_grace_s`` after its ``closes_at``; an aggregated
        one ``aggregated_grace_s`` after its intake closed (its runner may still be evaluating
        and publishing: closing it then would lose the outcome it is about to record).

        Returns:
            The ids of the rounds closed (as ``abandoned``).

        Raises:
            RoundInProgressError: a round of the model is still running.
        """
        closed: list[str] = []
        now = self.now()
        for state in (RoundState.OPEN, RoundState.AGGREGATED):
            for fed_round in self.catalog.list_rounds(self.model, state):
                doc = fed_round.summary.get("spec")
                since = RoundSpec.from_json(doc).closes_at_s if doc is not None else 0.0
                intake = fed_round.summary.get("intake_closed_at")
                if state == RoundState.AGGREGATED and isinstance(intake, str):
                    since = max(since, parse_stamp(intake, "intake_closed_at"))
                until = since + self.grace_s[state]
                if now < until:
                    raise RoundInProgressError(
                        f"round {fed_round.round_id} of model {self.model} is still "
                        f"{state.value} (its runner's until {utc_stamp(until)}); one round per "
                        "model at a time"
                    )
                message = (
                    f"left {state.value} past its deadline by a runner that stopped; closed "
                    "before the next round"
                )
                self.catalog.close_round(
                    fed_round.round_id, {"outcome": "abandoned", "message": message}
                )
                self.progress("fed_round_swept", {"round": fed_round.round_id, "was": state.value})
                closed.append(fed_round.round_id)
        return closed

    def run(self, round_id: str | None = None) -> RoundResult:
        """Run one round to its end (see the module docstring); the result.

        Whatever goes wrong once the round is open (the network, the store, an interrupt), the
        round is closed as ``failed`` with the error before it propagates: no round stays open.
        """
        spec, base = self.open(round_id)
        try:
            return self._run(spec, base)
        except BaseException as err:
            fed_round = self.catalog.get_round(spec.round_id)
            if fed_round is not None and fed_round.state != RoundState.CLOSED:
                message = str(err) or type(err).__name__
                self.catalog.close_round(spec.round_id, {"outcome": "failed", "message": message})
                self.progress("fed_round_failed", {"round": spec.round_id, "error": message})
            raise

    def _run(self, spec: RoundSpec, base: Mapping[str, np.ndarray]) -> RoundResult:
        reply = spec.to_json()
        with serve(self.session, fed_round_key(self.model), lambda _k, _p, _a: reply):
            n_updates = self._wait(spec)
        rid = spec.round_id
        if n_updates < self.rules.min_updates:
            why = "stopped" if self.stop.is_set() else f"closes_at {spec.closes_at} came"
            return self._abandon(
                spec, f"{why} with {n_updates} of the {self.rules.min_updates} updates needed"
            )
        self.catalog.aggregate_round(rid, {"intake_closed_at": utc_stamp(self.now())})
        updates, refused = load_updates(self.store, self.catalog, rid, base, spec.max_delta_norm)
        if len(updates) < self.rules.min_updates:
            return self._abandon(
                spec,
                f"{len(updates)} of {n_updates} updates passed the checks again; "
                f"{self.rules.min_updates} needed",
                {"refused": refused},
            )
        merged, combined = aggregate(base, updates, spec.max_delta_norm, self.rules.aggregation,
                                     max_pairs=spec.max_pairs,
                                     base_sha256=spec.base_sha256)  # fmt: skip
        refused = {**refused, **combined.refused}  # join the ones refused on reading
        combined = dataclasses.replace(combined, refused=refused)
        if len(combined.vehicles) < self.rules.min_updates:
            return self._abandon(
                spec,
                f"{len(combined.vehicles)} of {n_updates} updates are left after the checks and "
                f"screens; {self.rules.min_updates} needed",
                {"refused": refused, "clipped": dict(combined.clipped)},
            )
        step = self._momentum_step(spec, base, merged)
        self.progress("fed_round_aggregated", {
            "round": rid, "vehicles": len(combined.vehicles), "pairs": combined.pairs,
            "delta_norm": round(combined.delta_norm, 6), "refused": sorted(refused),
            "clipped": sorted(combined.clipped), "combiner": combined.combiner,
        })  # fmt: skip
        return self._publish(spec, step, combined)

    def _momentum_step(
        self, spec: RoundSpec, base: Mapping[str, np.ndarray], merged: Mapping[str, np.ndarray]
    ) -> MomentumStep:
        """The server step on the aggregate: ``server_lr`` on a round's aggregate, else
        ``first_server_lr``; momentum continuing the base round's buffer."""
        record = self.catalog.get_model(spec.model_name, spec.base_version)
        if record is not None and record.sha256 != spec.base_sha256:
            record = None
        on_round = record is not None and round_of(record) is not None
        momentum = self.rules.momentum if on_round else self.rules.first_momentum
        rate = f"server lr {momentum.lr:g} ({'on' if on_round else 'not on'} a round's aggregate)"
        if momentum.beta == 0:
            return apply_momentum(base, merged, momentum, note=f"momentum off (beta 0); {rate}")
        previous, from_round, note = (None, None, "base not in the catalog: momentum starts at 0")
        if record is not None:
            previous, from_round, note = previous_momentum(self.store, record)
        note = f"{note}; {rate}"
        return apply_momentum(base, merged, momentum, previous,
                              previous_round=from_round if previous is not None else None,
                              note=note)  # fmt: skip

    def _wait(self, spec: RoundSpec) -> int:
        """Updates held when ``min_updates`` arrived, ``closes_at`` came, or the runner stopped."""
        closes = spec.closes_at_s
        seen = -1
        while True:
            n = len(self.catalog.list_updates(spec.round_id))
            if n != seen:
                seen = n
                self.progress("fed_round_updates", {"round": spec.round_id, "updates": n})
            if n >= self.rules.min_updates or self.now() >= closes or self.stop.is_set():
                return n
            self.stop.wait(min(self.poll_s, max(closes - self.now(), 0.0)))

    def _abandon(
        self, spec: RoundSpec, message: str, extra: Mapping[str, Any] | None = None
    ) -> RoundResult:
        summary: dict[str, Any] = {"outcome": "abandoned", "message": message, **(extra or {})}
        fed_round = self.catalog.get_round(spec.round_id)
        if fed_round is not None and fed_round.state != RoundState.CLOSED:
            self.catalog.close_round(spec.round_id, summary)
        self.progress("fed_round_abandoned", {"round": spec.round_id, "message": message})
        return RoundResult(spec, "abandoned", f"round {spec.round_id} abandoned: {message}",
                           summary=summary)  # fmt: skip

    def _publish(
        self, spec: RoundSpec, step: MomentumStep, aggregate: AggregateSummary
    ) -> RoundResult:
        rid = spec.round_id
        run = self.write_candidate(spec, step.weights, aggregate)
        metrics = dict(self.evaluate(run))
        federated = {"round": rid, "base_version": spec.base_version,
                     "vehicles": list(aggregate.vehicles), "pairs": aggregate.pairs}  # fmt: skip
        try:
            result = publish(
                run, name=self.model, private_key=self.private_key, store=self.store,
                catalog=self.catalog, metrics=metrics, rule=self.gate,
                training={"eval_data": self.eval_data, "federated": federated},
                ttl_s=self.ttl_s, now=self.now,
            )  # fmt: skip
        except ModelGateError as err:
            summary: dict[str, Any] = {
                "outcome": "rejected", "message": str(err), "metrics": _plain(metrics),
                "aggregate": aggregate.to_dict(), "momentum": step.to_dict(),
            }  # fmt: skip
            self.catalog.close_round(rid, summary)
            self.progress("fed_round_rejected", {"round": rid, "message": str(err)})
            return RoundResult(spec, "rejected", str(err), aggregate, None, summary)
        record = result.record
        outcome: Outcome = "promoted" if result.created else "unchanged"
        momentum = step.to_dict()
        if step.beta > 0 and result.created:  # the next round on these weights continues it
            momentum["buffer"] = save_momentum(self.store, rid, step.buffer, record)
        message = (
            f"round {rid}: {len(aggregate.vehicles)} vehicles, {aggregate.pairs} pairs -> "
            f"model {record.name} {record.version} {record.state.value}"
            + (f" (release {result.release.sequence})" if result.release is not None else "")
            + ("" if result.created else " (these weights were published already)")
        )
        summary = {
            "outcome": outcome, "message": message, "candidate": record.version,
            "aggregate": aggregate.to_dict(), "momentum": momentum,
            "state": record.state.value, "metrics": _plain(metrics),
            "release": result.release.sequence if result.release is not None else None,
        }  # fmt: skip
        self.catalog.close_round(rid, summary)
        self.progress("fed_round_closed", {"round": rid, "outcome": outcome,
                                           "candidate": record.version})  # fmt: skip
        return RoundResult(spec, outcome, message, aggregate, result, summary)

    def write_candidate(
        self, spec: RoundSpec, merged: Mapping[str, np.ndarray], aggregate: AggregateSummary
    ) -> Path:
        """The aggregate as a ``best`` checkpoint of the base model's architecture."""
        key = model_manifest_key(spec.model_name, spec.base_version)
        manifest = ModelManifest.from_json(self.store.get_bytes(key), f"stored manifest {key}")
        config = ModelConfig.from_dict(manifest.model_config)
        model = build_model(config)
        try:
            model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in merged.items()})
        except RuntimeError as err:
            raise AggregationError(
                f"round {spec.round_id}: the aggregate does not fit model "
                f"{spec.model_name} {spec.base_version}: {err}"
            ) from err
        run = self.work_dir / spec.round_id
        save_checkpoint(
            run, "best", model, torch.optim.Adam(model.parameters()),
            {
                "model_config": config.to_dict(),
                "train_config": {"supervision": "federated"},
                "step": 0,
                "val_loss": None,
                "data": {"federated_round": spec.round_id, "base_version": spec.base_version,
                         "vehicles": len(aggregate.vehicles), "pairs": aggregate.pairs},
            },
        )  # fmt: skip
        return run


def _plain(metrics: Mapping[str, Any]) -> dict[str, Any]:
    return dict(json_safe(metrics))
