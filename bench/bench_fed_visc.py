"""Does federated VISC work? Vehicles of a new domain train on their own pseudo-labels. Resumable.

``OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/bench_fed_visc.py --work /tmp/fedvisc
[--base RUN] [--rounds 3] [--server-lr ETA ...] [--prox MU ...] [--pair MU:ETA ...]
[--momentum 0.5 0.9] [--central-steps N ...] [--central-budget N] [--retry-steps N ...]
[--retry-lr LR ...] [--reference NAME=RUN ...] [--stop-after N] [--until data|rounds|eval]
[--local-steps N] [--lr LR] [--max-pairs N] [--batch N] [--jobs N] [--quick]``

1. **Base** (domain A): ``--base RUN``, or trained here: ``visc sim --scenario urban-car``
   drives (seeds 1701-1706), ``visc label`` each, ``visc train flow --supervision visc`` at the
   training defaults (early stopping on the held-out log of the default split).
2. **Vehicles** (domain B, ``suburban-car``: another radar profile, another scene): four 20 s
   drives, one per vehicle (seeds 1801-1804), each labelled with ``visc label`` (the labeler's
   odometry and supervision libraries, which a vehicle runs on its own logs); a 10 s validation
   drive (seed 1811) to choose server learning rate η, FedProx μ and server momentum β and to
   gate rounds; two 10 s
   held-out drives (seeds 1821-1822) read only by the final scoring. No seed is used by another
   bench.
3. **Arms**, all from the same base, on the same vehicles and drives, ``--rounds`` K each:
   ``visc`` (each vehicle's local VISC objective on its own shard,
   :func:`edge_agent.local_visc.visc_update_from_shards`), ``visc prox μ`` (FedProx's proximal
   term), ``visc server lr η`` (the averaged delta scaled by η; ``--late-server-lr``: from
   round 2 on, after round 1's large domain-shift step), ``--pair`` (μ and η
   together), ``visc momentum β`` (server momentum), ``L_self`` (today's radar-only rounds,
   :func:`fed_steps.lself_update`) and ``central`` (the same local VISC training on the union of
   the four vehicles' pairs, the upper reference, with the federated arm's whole budget of local
   steps: K x vehicles x ``local_steps``; ``--central-steps`` adds others, e.g. K x
   ``local_steps``, the rounds' sequential steps). Every round follows today's rules
   (:class:`trainer.federated.RoundRules` defaults, its aggregate and server momentum, the
   edge's seed per round and vehicle) but for 25 local steps and 48 pairs per vehicle (CPU
   time), and today's gate (``ROUND_GATE``), judged on the validation drive against the latest
   promoted model: a promoted round is the next round's base, a rejected one is not (as
   ``visc train round`` does). Updates are cached by round number, μ and base weights, so arms
   whose bases agree (momentum's and the server rates' first rounds) share their vehicles'
   work. ``WORK/validation.md`` (written before any held-out drive is read; ``--until rounds``
   stops there) has each arm's validation EPE per round and the arm chosen on it: a variant
   only when 1 % (the gate's margin) better than the plain arm.
4. **Scoring**: the base and every round of every arm in ONE ``visc eval flow --compare`` on the
   held-out drives; per round the gate's verdict (validation) and whether a promoted round
   lowered held-out EPE; the variant chosen on the validation drive; the bytes each vehicle
   sent (each update's safetensors bytes + its request: key and signed attachment) against the
   bytes of the raw log and label shard it kept. ``WORK/results.md`` holds the tables.

``--retry-steps N`` / ``--retry-lr LR``: arms at today's server rate (η from round 2) whose
vehicles train N steps / at rate LR in a round after a rejected one (the round then repeats
the work from the same base). ``--stop-after N`` ends an arm after N rejected rounds in a row
(the gate has stopped promoting; ``--rounds`` caps it). ``--central-budget`` sets the first
central reference's steps (0: none); ``--reference NAME=RUN`` scores other runs beside it
(e.g. ``visc train flow --supervision visc`` at its defaults on the vehicles' drives, as a user
would train centrally).

``--local-steps``, ``--lr``, ``--max-pairs`` and ``--batch`` set every vehicle's round recipe
(and the central references'): a plan of its own, so a work folder of its own (``plan.json``).
``--jobs N`` trains N vehicles of a round at a time (forked processes, one thread each; the
same updates as one at a time).

Every step is skipped when its output exists, so a stopped run resumes. Training runs in this
process on one thread; ``--quick`` is a minutes-long smoke run of the whole chain.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from fed_steps import (
    VISC,
    Combine,
    RoundOutcome,
    Weights,
    aggregate_with,
    cached_update,
    compare,
    drive,
    lself_update,
    run_rounds,
    say,
    weights_of,
    write_aggregate,
)
from flow_tables import heavy, label

from edge_agent.federated import round_seed
from edge_agent.local_training import TrainingPlan
from edge_agent.local_visc import read_shard_samples, train_visc_locally, visc_update_from_shards
from edge_agent.radar_frames import RadarPair, log_pairs
from radarflow.model import RadarFlowNet
from shared.catalog import ModelRecord, ModelState
from shared.federated import FedUpdateHeader, LabelQuality, ShardUse, dump_update
from shared.files import write_text_atomic
from shared.logs import TopicNames
from shared.protocol import Signer, generate_keypair
from shared.transport.keys import fed_update_key
from shared.transport.messages import encode_attachment
from trainer.data import LogFiles, find_logs
from trainer.evaluation.harness import EvalPair, eval_pairs, evaluate, model_predictor
from trainer.federated import RoundRules, VehicleUpdate
from trainer.federated.momentum import apply_momentum
from trainer.federated.rounds import ROUND_GATE
from trainer.publishing import GateDecision, decide
from trainer.training import load_model

DEFAULT_VAL_SEEDS = (1811,)


def val_tag(seeds: Sequence[int]) -> str:
    """The suffix of the round ids and validation caches of the validation drives ``seeds``.

    Empty for the original drive (1811): its rounds and caches keep their names; other
    drives gate their own rounds (``-val1811-1812-1813``), so one work folder holds both.
    """
    if tuple(seeds) == DEFAULT_VAL_SEEDS:
        return ""
    return "-val" + "-".join(str(seed) for seed in seeds)


@dataclass(frozen=True)
class Plan:
    """Domains, seeds, lengths and round rules of one run (``FULL`` or ``QUICK``)."""

    base_scenario: str
    base_seeds: tuple[int, ...]
    base_seconds: float
    base_steps: int | None  # None: the training defaults (early stopping)
    scenario: str
    vehicle_seeds: tuple[int, ...]
    seconds: float  # each vehicle's drive
    val_seeds: tuple[int, ...]
    eval_seeds: tuple[int, ...]
    eval_seconds: float  # each validation and held-out drive
    rounds: int
    local_steps: int
    max_pairs: int
    # the bench's recipe before --lr/--batch (every table up to 2026-12-21's, and old work
    # folders' plan.json): RoundRules' defaults then, kept so those commands give those rounds
    learning_rate: float = 1e-4
    batch_pairs: int = 4

    @property
    def val_tag(self) -> str:
        """The suffix of every round id and validation cache of these validation drives."""
        return val_tag(self.val_seeds)

    def val_cache(self, run: Path) -> Path:
        """Where ``run``'s figures on these validation drives are kept."""
        return run / f"val{self.val_tag}.json"

    def rules(self) -> RoundRules:
        """Today's round rules but for the local steps, pair cap, learning rate and batch."""
        return RoundRules(local_steps=self.local_steps, max_pairs=self.max_pairs,
                          learning_rate=self.learning_rate,
                          batch_pairs=self.batch_pairs)  # fmt: skip


FULL = Plan("urban-car", tuple(range(1701, 1707)), 12.0, None, "suburban-car",
            (1801, 1802, 1803, 1804), 20.0, (1811,), (1821, 1822), 10.0, 3, 25, 48)  # fmt: skip
QUICK = Plan("urban-car", (1701, 1702), 3.0, 6, "suburban-car", (1801, 1802, 1803, 1804), 3.0,
             (1811,), (1821,), 3.0, 2, 3, 16)  # fmt: skip


def labelled(folder: Path, seeds: Sequence[int], seconds: float, scenario: str) -> list[Path]:
    """Drives ``seeds`` in ``folder``, each with its label shard beside it; their MCAPs."""
    mcaps = [drive(folder, seed, seconds, scenario) for seed in seeds]
    for mcap in mcaps:
        label(mcap)
    return mcaps


def trained_base(work: Path, plan: Plan) -> Path:
    """The domain-A VISC base, trained here at the training defaults unless it exists."""
    run = work / "runs" / "base"
    if (run / "best.json").is_file() and not (run / ".training").exists():
        return run
    data = work / "base-data"
    labelled(data, plan.base_seeds, plan.base_seconds, plan.base_scenario)
    run.mkdir(parents=True, exist_ok=True)
    (run / ".training").touch()
    cmd = [VISC, "train", "flow", "--data", str(data), "--supervision", "visc", "--out",
           str(run), "--seed", "0", "--device", "cpu", "--log-every", "50"]  # fmt: skip
    if plan.base_steps is not None:
        cmd += ["--steps", str(plan.base_steps), "--val-every", str(plan.base_steps),
                "--batch-size", "4"]  # fmt: skip
    if (run / "last.json").is_file():
        cmd.append("--resume")
    heavy(cmd, run.with_suffix(".log"))
    (run / ".training").unlink()
    return run


def val_metrics(run: Path, pairs: Sequence[EvalPair], cache: Path) -> dict[str, Any]:
    """The harness's figures of ``run`` on the validation ``pairs`` (cached in ``cache``)."""
    if cache.is_file():
        cached: dict[str, Any] = json.loads(cache.read_text())
        return cached
    model, _ = load_model(run)
    metrics = evaluate(model_predictor(model), pairs).to_dict()
    cache.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(cache, json.dumps(metrics, indent=2) + "\n")
    return metrics


def promoted(version: str, metrics: dict[str, Any]) -> ModelRecord:
    """A promoted catalog record carrying ``metrics``, as the gate reads the latest model."""
    return ModelRecord("radar-flow", version, ModelState.PROMOTED, "0" * 64, "", metrics, {},
                       0.0, 0.0)  # fmt: skip


class Gate:
    """Today's round gate (``ROUND_GATE``) on the validation drives, one per arm.

    A round whose aggregate passes against the latest promoted model is promoted: it becomes
    the latest, and the next round's base (its momentum buffer too).
    """

    def __init__(self, pairs: Sequence[EvalPair], base_metrics: dict[str, Any], plan: Plan):
        self.pairs = pairs
        self.plan = plan
        self.latest = promoted("base", base_metrics)
        self.latest_round: str | None = None
        self.verdicts: dict[str, GateDecision] = {}

    def __call__(self, round_id: str, run: Path) -> bool:
        metrics = val_metrics(run, self.pairs, self.plan.val_cache(run))
        verdict = decide(ROUND_GATE, metrics, self.latest)
        self.verdicts[round_id] = verdict
        if verdict.passed:
            self.latest = promoted(round_id, metrics)
            self.latest_round = round_id
        return verdict.passed


def server_step(work: Path, rules: RoundRules, gate: Gate) -> Combine:
    """The round runner's aggregate under ``rules``, then their server momentum (FedAvgM).

    The buffer continues from the latest promoted round's (kept beside its checkpoint), and
    starts at 0 on the base, as the round runner does (:mod:`trainer.federated.momentum`).
    """
    average = aggregate_with(rules)
    momentum = rules.momentum
    if momentum.identity:
        return average

    def combine(
        round_id: str, current: Weights, updates: list[VehicleUpdate]
    ) -> tuple[Weights, dict[str, Any]]:
        merged, summary = average(round_id, current, updates)
        previous, note = None, "on the base: momentum starts at 0"
        if momentum.beta == 0:
            note = "momentum off (beta 0)"
        elif gate.latest_round is not None:
            with np.load(work / "runs" / gate.latest_round / "momentum.npz") as kept:
                previous = {k: kept[k] for k in kept.files}
            note = f"continues {gate.latest_round}'s buffer"
        step = apply_momentum(current, merged, momentum, previous,
                              previous_round=gate.latest_round, note=note)  # fmt: skip
        (work / "runs" / round_id).mkdir(parents=True, exist_ok=True)
        np.savez(work / "runs" / round_id / "momentum.npz", **cast(dict[str, Any], step.buffer))
        # From a zero buffer at server rate 1 the step is the aggregate itself; keeping its very
        # bytes lets the next round's vehicles share the plain arm's updates (same base, seeds).
        new = merged if previous is None and momentum.lr == 1.0 else step.weights
        return new, {**summary, "momentum": step.to_dict()}

    return combine


def visc_update(
    folder: Path,
    seed_key: str,
    vehicle: str,
    network: RadarFlowNet,
    shard: Path,
    rules: RoundRules,
    mu: float,
) -> tuple[VehicleUpdate, dict[str, Any]]:
    """One vehicle's local VISC update on its own label shard (the edge's function), cached.

    The edge's seed of round ``seed_key`` and ``vehicle`` shuffles its batches.
    """

    def train() -> tuple[Weights, dict[str, Any]]:
        plan = TrainingPlan(rules.local_steps, rules.learning_rate, rules.batch_pairs,
                            rules.min_pairs, seed=round_seed(seed_key, vehicle), threads=1,
                            proximal_mu=mu)  # fmt: skip
        update = visc_update_from_shards(network, [shard], plan, max_pairs=rules.max_pairs)
        say(f"{folder.name} {vehicle}: {update.n_pairs} pairs, VISC loss {update.loss_before:.4f} "
            f"-> {update.loss_after:.4f} in {update.seconds:.1f}s")  # fmt: skip
        facts = {"vehicle": vehicle, "round": seed_key, "update_dir": str(folder),
                 "n_pairs": update.n_pairs,
                 "steps": update.steps, "proximal_mu": mu, "loss_before": update.loss_before,
                 "loss_after": update.loss_after, "terms": dict(update.terms),
                 "seconds": round(update.seconds, 2),
                 "shards": [s.to_json() for s in update.shards],
                 "label_quality": update.quality.to_json() if update.quality else None,
                 }  # fmt: skip
        return {k: v.numpy() for k, v in update.state.items()}, facts

    return cached_update(folder, vehicle, train)


@dataclass(frozen=True)
class FedArm:
    """One federated arm: its row name, local objective, FedProx μ, server momentum β and server
    learning rate η, from round ``lr_from`` on (before it η 1); ``retry_steps`` and ``retry_lr``
    (0: the plan's): the vehicles' local steps and learning rate in a round after a rejected one."""

    name: str
    objective: str  # "visc" or "self"
    mu: float = 0.0
    beta: float = 0.0
    server_lr: float = 1.0
    lr_from: int = 1
    retry_steps: int = 0
    retry_lr: float = 0.0

    @property
    def slug(self) -> str:
        """The arm's part of its round ids (ids allow letters, digits, ``-``, ``_``, ``.``)."""
        return (
            self.objective
            + (f"-prox{self.mu:g}" if self.mu else "")
            + (f"-mom{self.beta:g}" if self.beta else "")
            + (f"-lr{self.server_lr:g}" if self.server_lr != 1.0 else "")
            + (f"from{self.lr_from}" if self.server_lr != 1.0 and self.lr_from > 1 else "")
            + (f"-retry{self.retry_steps}" if self.retry_steps else "")
            + (f"-retrylr{self.retry_lr:g}" if self.retry_lr else "")
        )

    def prefix(self, plan: Plan) -> str:
        """The arm's round ids but for ``-r{k}`` (with the validation drives' tag)."""
        return f"fedvisc-{self.slug}{plan.val_tag}"

    def local_rules(self, rules: RoundRules, k: int, gate: Gate) -> RoundRules:
        """``rules`` for round ``k``: the retry steps and rate when round k - 1 was rejected."""
        before = gate.verdicts.get(f"{self.prefix(gate.plan)}-r{k - 1}")
        if before is None or before.passed:
            return rules
        return replace(rules, local_steps=self.retry_steps or rules.local_steps,
                       learning_rate=self.retry_lr or rules.learning_rate)  # fmt: skip


def run_arm(
    work: Path,
    arm: FedArm,
    plan: Plan,
    base: RadarFlowNet,
    gate: Gate,
    shards: dict[str, Path],
    pairs: dict[str, list[RadarPair]],
    jobs: int = 1,
) -> list[RoundOutcome]:
    """The arm's rounds under today's rules, gated on the validation drives (``jobs``
    vehicles training at a time)."""
    rules = plan.rules()

    def local(round_id: str, vehicle: str, network: RadarFlowNet) -> tuple[VehicleUpdate, Any]:
        if arm.objective == "self":
            return lself_update(work / "updates" / round_id, round_id, vehicle, network,
                                pairs[vehicle], rules, rules.learning_rate)  # fmt: skip
        # Keyed by what decides the update (round number, μ, the base's weights), not by the
        # arm: arms whose bases agree share their vehicles' work (momentum's first rounds).
        k = round_id.rsplit("-r", 1)[1]
        digest = hashlib.sha256(dump_update(weights_of(network))).hexdigest()[:16]
        these = arm.local_rules(rules, int(k), gate)
        steps = "" if these.local_steps == rules.local_steps else f"-s{these.local_steps}"
        lr = "" if these.learning_rate == rules.learning_rate else f"-lr{these.learning_rate:g}"
        folder = work / "updates" / f"visc-mu{arm.mu:g}-r{k}-{digest}{steps}{lr}"
        return visc_update(folder, f"fedvisc-r{k}", vehicle, network, shards[vehicle], these,
                           arm.mu)  # fmt: skip

    # Round 1 at η 1 whatever the rules' default, as the round runner's first_server_lr 1 on a
    # base that is not a round's aggregate.
    early = server_step(work, replace(rules, momentum_beta=arm.beta, server_lr=1.0), gate)
    late = server_step(work, replace(rules, momentum_beta=arm.beta, server_lr=arm.server_lr), gate)

    def step(round_id: str, current: Weights, updates: list[VehicleUpdate]
             ) -> tuple[Weights, dict[str, Any]]:  # fmt: skip
        k = int(round_id.rsplit("-r", 1)[1])
        return (late if k >= arm.lr_from else early)(round_id, current, updates)

    return run_rounds(work, arm.prefix(plan), plan.rounds, base, list(shards), local, step,
                      gate, jobs)  # fmt: skip


def central(
    work: Path, plan: Plan, base: RadarFlowNet, shards: dict[str, Path], steps: int
) -> tuple[str, Path, dict[str, Any]]:
    """A reference: the same local VISC training for ``steps`` on the union of the vehicles' pairs.

    The same pairs (each vehicle's first ``max_pairs``), objective, optimiser and learning rate
    as the vehicles, from the same base, in one run. With rounds x vehicles x ``local_steps``
    steps it has the federated arm's whole budget: the upper reference.
    """
    run = work / "runs" / f"central-{steps}steps-1"
    facts_path = run / "central.json"
    if (run / "best.json").is_file() and facts_path.is_file():
        return f"central {steps} steps", run, json.loads(facts_path.read_text())
    rules = plan.rules()
    samples = [s for path in shards.values()
               for s in read_shard_samples([path], rules.max_pairs).samples]  # fmt: skip
    train_plan = TrainingPlan(steps, rules.learning_rate, rules.batch_pairs, rules.min_pairs,
                              seed=1, threads=1)  # fmt: skip
    update = train_visc_locally(base, samples, train_plan)
    facts = {"steps": steps, "n_pairs": update.n_pairs, "loss_before": update.loss_before,
             "loss_after": update.loss_after, "seconds": round(update.seconds, 2)}  # fmt: skip
    write_aggregate(run, base, {k: v.numpy() for k, v in update.state.items()},
                    {"central_steps": steps, "pairs": update.n_pairs})  # fmt: skip
    write_text_atomic(facts_path, json.dumps(facts, indent=2) + "\n")
    say(f"central: {update.n_pairs} pairs, {steps} steps, VISC loss {update.loss_before:.4f} -> "
        f"{update.loss_after:.4f} in {update.seconds:.0f}s")  # fmt: skip
    return f"central {steps} steps", run, facts


def request_bytes(vehicle: str, round_id: str, payload: bytes, facts: dict[str, Any]) -> int:
    """The bytes of an update's request besides the payload: its key and signed attachment.

    The attachment is what the edge signs: the auth fields and the header's fields (with the
    shards trained on and their label quality when the update has them). Zenoh's own framing
    is not counted.
    """
    shards = facts.get("shards")
    quality = facts.get("label_quality")
    header = FedUpdateHeader(
        round_id, hashlib.sha256(payload).hexdigest(), len(payload), int(facts["n_pairs"]),
        float(facts["loss_before"]), float(facts["loss_after"]),
        shards=tuple(ShardUse(**s) for s in shards) if shards else None,
        label_quality=LabelQuality(**quality) if quality else None,
    )  # fmt: skip
    fields = header.to_fields()
    key = fed_update_key(vehicle, round_id)
    private, _ = generate_keypair()
    attachment = Signer(vehicle, private).attachment(key, payload, fields)
    return len(key.encode()) + len(encode_attachment(attachment) or b"")


def traffic(outcomes: list[RoundOutcome], logs: dict[str, Path], shards: dict[str, Path]
            ) -> list[dict[str, Any]]:  # fmt: skip
    """Per vehicle: bytes sent over the arm's rounds against the log and shard it kept."""
    rows = []
    for vehicle, mcap in logs.items():
        payload = request = 0
        for o in outcomes:
            (facts,) = [f for f in o.summary["vehicles"] if f["vehicle"] == vehicle]
            data = (Path(facts["update_dir"]) / f"{vehicle}.safetensors").read_bytes()
            payload += len(data)
            request += request_bytes(vehicle, o.round_id, data, facts)
        rows.append({"vehicle": vehicle, "rounds": len(outcomes), "payload": payload,
                     "request": request, "log": mcap.stat().st_size,
                     "shard": shards[vehicle].stat().st_size})  # fmt: skip
    return rows


def todays(arm: FedArm) -> bool:
    """Whether ``arm`` runs today's round defaults (η ``server_lr`` from round 2, nothing else)."""
    rules = RoundRules()
    lr_from = 2 if rules.server_lr != 1.0 else 1  # at η 1 the "from round 2" is no change
    return (arm.objective, arm.server_lr, arm.lr_from, arm.mu, arm.beta, arm.retry_steps,
            arm.retry_lr) == ("visc", rules.server_lr, lr_from, rules.proximal_mu,
                              rules.momentum_beta, 0, 0.0)  # fmt: skip


def plain_arm(arms: list[tuple[FedArm, list[RoundOutcome], Gate]]) -> tuple[FedArm, Gate]:
    """The arm a variant must beat: today's defaults when run, else the first VISC arm."""
    visc = [(a, g) for a, _, g in arms if a.objective == "visc"]
    return next(((a, g) for a, g in visc if todays(a)), visc[0])


def chosen_arm(arms: list[tuple[FedArm, list[RoundOutcome], Gate]]) -> tuple[FedArm, Gate]:
    """The VISC arm chosen on the validation drives, by its latest promoted model's EPE.

    A variant replaces the plain arm (:func:`plain_arm`) only when it beats it by the round
    gate's margin (1 %): a smaller difference is within a round's noise.
    """
    visc = [(a, g) for a, _, g in arms if a.objective == "visc"]
    plain, best = plain_arm(arms), min(visc, key=lambda ag: ag[1].latest.metrics["epe_m"])
    margin = 1.0 + ROUND_GATE.max_regression
    if best[1].latest.metrics["epe_m"] < margin * plain[1].latest.metrics["epe_m"]:
        return best
    return plain


KEYS = ("epe_m", "epe_static_m", "epe_dynamic_m", "acc_r", "miou")


def round_rows(
    arm: FedArm, outcomes: list[RoundOutcome], gate: Gate, held: dict[str, Any], base: str
) -> tuple[list[str], str]:
    """The arm's table rows and the row name of its latest promoted model after K rounds."""
    lines, latest = [], base
    for k, o in enumerate(outcomes, start=1):
        name = f"{arm.name} r{k}"
        verdict = gate.verdicts[o.round_id]
        val = json.loads(gate.plan.val_cache(o.run).read_text())["epe_m"]
        m = held[name]
        if verdict.passed:
            lower = m["epe_m"] < held[latest]["epe_m"]
            effect = f"{'yes' if lower else 'NO'} ({m['epe_m'] - held[latest]['epe_m']:+.4f})"
            latest = name
        else:
            effect = "–"
        cells = [f"{m[key]:.4f}" if key == "epe_m" else f"{m[key]:.3f}" for key in KEYS]
        gate_cell = "promoted" if verdict.passed else "rejected: " + verdict.reason.split(":")[0]
        lines.append(f"| {name} | {val:.4f} | {gate_cell} | " + " | ".join(cells)
                     + f" | {effect} |")  # fmt: skip
    return lines, latest


def step_budget(outcomes: list[RoundOutcome]) -> int:
    """The local steps the vehicles took over ``outcomes`` (central's budget to match)."""
    return sum(int(f.get("steps", 0)) for o in outcomes for f in o.summary["vehicles"])


def report(
    held: dict[str, Any],
    base_name: str,
    base_val: dict[str, Any],
    arms: list[tuple[FedArm, list[RoundOutcome], Gate]],
    refs: list[tuple[str, Path, dict[str, Any]]],
    sent: list[dict[str, Any]],
) -> str:
    """The Markdown results: per arm and round, the choice on validation, fed/central, bytes."""
    head = ("| model | val EPE m | gate on val (ROUND_GATE) | held-out EPE m | EPE static | "
            "EPE dyn | AccR | mIoU | promoted: held-out EPE lower than the latest? |")  # fmt: skip
    b = held[base_name]
    lines = [head, "| --- | ---: | --- |" + " ---: |" * 5 + " --- |",
             f"| {base_name} | {base_val['epe_m']:.4f} | (latest promoted) | "
             + " | ".join(f"{b[k]:.4f}" if k == "epe_m" else f"{b[k]:.3f}" for k in KEYS)
             + " | – |"]  # fmt: skip
    finals: dict[str, str] = {}
    for arm, outcomes, gate in arms:
        rows, latest = round_rows(arm, outcomes, gate, held, base_name)
        lines += rows
        finals[arm.name] = latest
    for name, run, _facts in refs:
        m = held[name]
        val = json.loads(arms[0][2].plan.val_cache(run).read_text())["epe_m"]
        lines.append(f"| {name} | {val:.4f} | – | "
                     + " | ".join(f"{m[k]:.4f}" if k == "epe_m" else f"{m[k]:.3f}" for k in KEYS)
                     + " | – |")  # fmt: skip
    central_name = refs[0][0]
    central_epe = held[central_name]["epe_m"]
    chosen, _ = chosen_arm(arms)
    lines += ["", "Latest promoted model of each arm after its rounds, held-out EPE against "
              f"{central_name} ({central_epe:.4f} m, the upper reference):", ""]  # fmt: skip
    for arm, outcomes, _ in arms:
        final = finals[arm.name]
        last = f"{arm.name} r{len(outcomes)}"
        mark = " (chosen on the validation drives)" if arm is chosen else ""
        epe, last_epe = held[final]["epe_m"], held[last]["epe_m"]
        others = "".join(f"; {epe / held[n]['epe_m']:.3f}× {n}" for n, _, _ in refs[1:])
        lines.append(f"- {arm.name}{mark}: {final}, held-out EPE {epe:.4f} = "
                     f"{epe / central_epe:.3f}× central{others}; its last aggregate "
                     f"{last_epe:.4f} = {last_epe / central_epe:.3f}×; local steps, all "
                     f"vehicles and rounds: {step_budget(outcomes)}")  # fmt: skip
    lines += ["", "| vehicle | rounds | update payloads B | requests B (key + signed "
              "attachment) | sent B | raw log kept B | label shard kept B | sent / log |",
              "| --- |" + " ---: |" * 7]  # fmt: skip
    for row in sent:
        total = row["payload"] + row["request"]
        lines.append(f"| {row['vehicle']} | {row['rounds']} | {row['payload']:,} | "
                     f"{row['request']:,} | {total:,} | {row['log']:,} | {row['shard']:,} | "
                     f"{total / row['log']:.4f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def validation_report(
    arms: list[tuple[FedArm, list[RoundOutcome], Gate]], base_val: dict[str, Any]
) -> str:
    """Per arm and round the validation EPE and the gate's verdict; the arm chosen on them.

    Only the validation drives are read: this is what chooses the defaults (``--until rounds``
    writes it before any held-out drive is scored).
    """
    k = max(len(o) for _, o, _ in arms)
    lines = ["| arm | " + " | ".join(f"r{i} val EPE m (gate)" for i in range(1, k + 1))
             + " | latest promoted | its val EPE m | AccR | mIoU |",
             "| --- |" + " --- |" * k + " --- | ---: | ---: | ---: |",
             "| base |" + " – |" * k + f" base | {base_val['epe_m']:.4f} | "
             f"{base_val['acc_r']:.3f} | {base_val['miou']:.3f} |"]  # fmt: skip
    for arm, outcomes, gate in arms:
        cells = []
        for o in outcomes:
            val = json.loads(gate.plan.val_cache(o.run).read_text())["epe_m"]
            mark = "promoted" if gate.verdicts[o.round_id].passed else "rejected"
            cells.append(f"{val:.4f} ({mark})")
        cells += ["–"] * (k - len(cells))  # an arm stopped early (--stop-after)
        m = gate.latest.metrics
        lines.append(f"| {arm.name} | " + " | ".join(cells)
                     + f" | {gate.latest.version} | {m['epe_m']:.4f} | {m['acc_r']:.3f} | "
                     f"{m['miou']:.3f} |")  # fmt: skip
    chosen, gate = chosen_arm(arms)
    lines += ["", f"Chosen on the validation drives (a variant only if 1 % better than "
              f"{plain_arm(arms)[0].name}): {chosen.name} (μ {chosen.mu:g}, β "
              f"{chosen.beta:g}, η {chosen.server_lr:g}), latest promoted val EPE "
              f"{gate.latest.metrics['epe_m']:.4f} m."]  # fmt: skip
    return "\n".join(lines) + "\n"


def validation_logs(folder: Path, seeds: Sequence[int]) -> list[LogFiles]:
    """The logs of the validation drives ``seeds`` in ``folder`` (one ``s{seed}`` each)."""
    wanted = {f"s{seed}" for seed in seeds}
    logs = [files for files in find_logs(folder) if files.vehicle in wanted]
    if {files.vehicle for files in logs} != wanted:
        raise SystemExit(f"{folder}: validation drives {sorted(wanted)} not all there")
    return logs


def reference(text: str) -> tuple[str, Path]:
    """``NAME=RUN`` of ``--reference``: a row name and a trained run folder."""
    name, sep, run = text.partition("=")
    if not sep or not name or not (Path(run) / "best.json").is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=RUN with RUN/best.json")
    return name, Path(run)


def pair(text: str) -> tuple[float, float]:
    """``MU:ETA`` of ``--pair``: a FedProx μ and a server learning rate η together."""
    mu, _, eta = text.partition(":")
    try:
        return float(mu), float(eta)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not MU:ETA") from err


def check_plan(work: Path, plan: Plan) -> None:
    """Keep ``WORK/plan.json``; refuse a plan other than it but for the number of rounds.

    Rounds and updates are cached by round id, so a work folder holds one plan's rounds only.
    A field the kept plan lacks (added since it was written) holds its default there.
    """
    path = work / "plan.json"
    free = ("rounds", "val_seeds")  # rounds and validation caches carry the validation tag
    mine = {k: v for k, v in asdict(plan).items() if k != "rounds"}
    if path.is_file():
        added = {f.name: f.default for f in fields(Plan) if f.default is not MISSING}
        kept = {k: v for k, v in {**added, **json.loads(path.read_text())}.items()
                if k not in free}  # fmt: skip
        if kept != {k: v for k, v in json.loads(json.dumps(mine)).items() if k not in free}:
            raise SystemExit(f"{work} holds another plan's rounds ({path}): use another --work")
        return
    write_text_atomic(path, json.dumps(mine, indent=2) + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/fedvisc"))
    parser.add_argument("--base", type=Path, help="domain-A VISC run (default: train one)")
    parser.add_argument("--base-name", default="base (urban-car VISC)", help="its row name")
    parser.add_argument("--rounds", type=int, help="rounds per arm (default 3; quick 2)")
    parser.add_argument("--local-steps", type=int, help="each vehicle's steps a round (25)")
    parser.add_argument("--lr", type=float, help="the vehicles' (and central) learning rate")
    parser.add_argument("--max-pairs", type=int, help="each vehicle's pair cap (48)")
    parser.add_argument("--batch", type=int, help="the vehicles' (and central) batch (4)")
    parser.add_argument("--prox", type=float, nargs="*", default=[],
                        help="FedProx μ candidates, server lr 1 (default none)")  # fmt: skip
    parser.add_argument("--server-lr", type=float, nargs="*", default=[],
                        help="server learning rate η candidates, μ 0 (default none)")  # fmt: skip
    parser.add_argument("--late-server-lr", type=float, nargs="*", default=[],
                        help="server lr η candidates from round 2 on (round 1 at η 1)")  # fmt: skip
    parser.add_argument("--pair", type=pair, nargs="*", default=[],
                        help="MU:ETA arms: FedProx μ and server lr η together")  # fmt: skip
    parser.add_argument("--momentum", type=float, nargs="*", default=[0.5, 0.9],
                        help="server momentum β candidates")  # fmt: skip
    parser.add_argument("--central-steps", type=int, nargs="*", default=[],
                        help="more central references, steps each (e.g. K x 25)")  # fmt: skip
    parser.add_argument(
        "--central-budget",
        type=int,
        metavar="N",
        help="the first central reference's steps (K x vehicles x steps; 0: none, the first "
        "--reference is the reference instead)",
    )
    parser.add_argument("--retry-steps", type=int, nargs="*", default=[],
                        help="arms at the default server lr: steps after a rejection")  # fmt: skip
    parser.add_argument("--retry-lr", type=float, nargs="*", default=[],
                        help="arms at the default server lr: lr after a rejection")  # fmt: skip
    parser.add_argument("--reference", type=reference, nargs="*", default=[],
                        help="NAME=RUN: other trained runs scored beside (e.g. visc train "
                        "flow at its defaults on the vehicles' drives)")  # fmt: skip
    parser.add_argument(
        "--stop-after",
        type=int,
        default=0,
        metavar="N",
        help="end an arm after N rejected rounds in a row (0: run --rounds)",
    )
    parser.add_argument("--val-seeds", type=int, nargs="+", metavar="SEED",
                        help="validation drives of the gate and every choice (default 1811; "
                        "never a held-out seed)")  # fmt: skip
    parser.add_argument("--plain", nargs="*", choices=["visc", "self"], default=["visc", "self"],
                        help="plain arms: FedAvg (visc), L_self (default both)")  # fmt: skip
    parser.add_argument("--jobs", type=int, default=1,
                        help="vehicles training at a time, a process each (default 1)")  # fmt: skip
    parser.add_argument("--until", choices=["data", "rounds", "eval"], default="eval")
    parser.add_argument("--quick", action="store_true", help="tiny drives and rounds (smoke)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    plan = QUICK if args.quick else FULL
    if args.rounds:
        plan = replace(plan, rounds=args.rounds)
    if args.local_steps:
        plan = replace(plan, local_steps=args.local_steps)
    if args.lr:
        plan = replace(plan, learning_rate=args.lr)
    if args.max_pairs:
        plan = replace(plan, max_pairs=args.max_pairs)
    if args.batch:
        plan = replace(plan, batch_pairs=args.batch)
    if args.val_seeds:
        plan = replace(plan, val_seeds=tuple(args.val_seeds))
    if set(plan.val_seeds) & set(plan.eval_seeds):
        parser.error(f"--val-seeds must not name a held-out drive {plan.eval_seeds}")
    if args.central_budget == 0 and not args.reference:
        parser.error("--central-budget 0 needs a --reference to compare with")
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    check_plan(work, plan)
    base_run: Path = args.base or trained_base(work, plan)
    mcaps = labelled(work / "vehicles", plan.vehicle_seeds, plan.seconds, plan.scenario)
    for seeds, split in ((plan.val_seeds, "val"), (plan.eval_seeds, "eval")):
        for seed in seeds:
            drive(work / split, seed, plan.eval_seconds, plan.scenario)
    if args.until == "data":
        return 0
    rules = plan.rules()
    logs = {f"car-{seed}": m for seed, m in zip(plan.vehicle_seeds, mcaps, strict=True)}
    shards = {v: m.with_name(m.name.removesuffix(".mcap") + ".labels.npz") for v, m in logs.items()}
    radar = TopicNames().radar
    pairs = {v: log_pairs(m, radar)[: rules.max_pairs] for v, m in logs.items()}
    say(f"base {base_run}; rules {rules}; radar pairs per vehicle "
        + ", ".join(f"{v} {len(p)}" for v, p in pairs.items()))  # fmt: skip
    base, _ = load_model(base_run)
    val_pairs = eval_pairs(validation_logs(work / "val", plan.val_seeds))
    base_val = val_metrics(base_run, val_pairs, work / f"base.val{plan.val_tag}.json")
    plain = [FedArm("visc", "visc"), FedArm("L_self (radar only)", "self")]
    plain = [arm for arm in plain if arm.objective in args.plain]
    # The server-side arms first: their first rounds reuse the plain arm's vehicle updates.
    variants = [FedArm(f"visc server lr η {lr:g}", "visc", server_lr=lr) for lr in args.server_lr]
    variants += [FedArm(f"visc server lr η {lr:g} from r2", "visc", server_lr=lr, lr_from=2)
                 for lr in args.late_server_lr]  # fmt: skip
    variants += [FedArm(f"visc prox μ {mu:g}", "visc", mu=mu) for mu in args.prox]
    variants += [FedArm(f"visc prox μ {mu:g} + server lr η {lr:g}", "visc", mu=mu, server_lr=lr)
                 for mu, lr in args.pair]  # fmt: skip
    variants += [FedArm(f"visc momentum β {b:g}", "visc", beta=b) for b in args.momentum]
    eta = 1.5  # the retry arms were measured at the server rate of their day (RoundRules then)
    variants += [
        FedArm(
            f"visc η {eta:g} from r2, {n} local steps after a rejection",
            "visc",
            server_lr=eta,
            lr_from=2,
            retry_steps=n,
        )
        for n in args.retry_steps
    ]
    variants += [
        FedArm(
            f"visc η {eta:g} from r2, local lr {lr:g} after a rejection",
            "visc",
            server_lr=eta,
            lr_from=2,
            retry_lr=lr,
        )
        for lr in args.retry_lr
    ]

    def rounds_of(arm: FedArm) -> tuple[FedArm, list[RoundOutcome], Gate]:
        # With --stop-after, one round more at a time (the earlier ones read back from their
        # folders, under a fresh gate) until that many rejections in a row or --rounds.
        k = 1 if args.stop_after else plan.rounds
        while True:
            gate = Gate(val_pairs, base_val, plan)
            outcomes = run_arm(work, arm, replace(plan, rounds=k), base, gate, shards, pairs,
                               args.jobs)  # fmt: skip
            tail = outcomes[-args.stop_after :] if args.stop_after else []
            stalled = len(tail) == args.stop_after and not any(o.accepted for o in tail)
            if k >= plan.rounds or stalled:
                return arm, outcomes, gate
            k += 1

    # The plain arms and the reference first, so a run cut short has the comparison that counts.
    done = [rounds_of(arm) for arm in plain]
    budget = args.central_budget
    if budget is None:
        budget = plan.rounds * len(shards) * plan.local_steps
    refs = [central(work, plan, base, shards, budget)] if budget else []
    refs += [central(work, plan, base, shards, n) for n in args.central_steps if n != budget]
    refs += [(name, run, {}) for name, run in args.reference]
    done += [rounds_of(arm) for arm in variants]
    for _name, run, _facts in refs:
        val_metrics(run, val_pairs, plan.val_cache(run))
    chosen = validation_report(done, base_val)
    write_text_atomic(work / f"validation{plan.val_tag}.md", chosen)
    print(chosen)
    if args.until == "rounds":
        return 0
    rows: list[tuple[str, Path]] = [(args.base_name, base_run)]
    for arm, outcomes, _ in done:
        rows += [(f"{arm.name} r{k}", o.run) for k, o in enumerate(outcomes, start=1)]
    rows += [(name, run) for name, run, _ in refs]
    held = compare(work / f"eval-report{plan.val_tag}", rows, work / "eval")["methods"]
    # the bytes of the first VISC arm (a radar-only arm's updates are not kept as files)
    visc_arms = [outcomes for arm, outcomes, _ in done if arm.objective == "visc"]
    sent = traffic(visc_arms[0], logs, shards) if visc_arms else []
    text = report(held, args.base_name, base_val, done, refs, sent)
    text += (f"\nHeld-out: {held[args.base_name]['pairs']} pairs ({plan.scenario} seeds "
             f"{', '.join(map(str, plan.eval_seeds))}); validation {len(val_pairs)} pairs (seeds "
             f"{', '.join(map(str, plan.val_seeds))}); vehicles "
             + ", ".join(f"{v} ({len(p)} radar pairs)" for v, p in pairs.items())
             + f"; rules {rules}; gate {ROUND_GATE}\n")  # fmt: skip
    write_text_atomic(work / f"results{plan.val_tag}.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(main())
