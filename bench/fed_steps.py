"""Steps the federated benches share (``bench_fed_accuracy.py``, ``bench_fed_visc.py``).

Simulated drives, a radar-only L_self vehicle update, a round as a checkpoint that ``visc eval
flow --model`` loads, a sequence of rounds with a pluggable local update and combiner, and one
``visc eval flow --compare`` of many models. Every step is skipped when its output exists, so a
stopped bench resumes.
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from edge_agent.federated import round_seed
from edge_agent.local_training import TrainingPlan, train_locally
from edge_agent.radar_frames import RadarPair
from radarflow.model import RadarFlowNet, build_model
from shared.federated import dump_update, load_update
from shared.files import write_atomic, write_text_atomic
from trainer.federated import RoundRules, VehicleUpdate, aggregate, fedavg
from trainer.training import load_model, save_checkpoint

VISC = str(Path(sys.executable).with_name("visc"))

Weights = dict[str, np.ndarray]
#: One vehicle's answer to a round: (round id, vehicle, the round's base) -> update and facts.
LocalStep = Callable[[str, str, RadarFlowNet], tuple[VehicleUpdate, dict[str, Any]]]
#: The server's step: (round id, round base, updates) -> new weights and a JSON summary.
Combine = Callable[[str, Weights, list[VehicleUpdate]], tuple[Weights, dict[str, Any]]]
#: Whether a round's aggregate becomes the next round's base: (round id, its run folder).
Accept = Callable[[str, Path], bool]


@dataclass(frozen=True)
class RoundOutcome:
    """One round of a sequence: its id, checkpoint folder, summary, and whether it was kept."""

    round_id: str
    run: Path
    summary: dict[str, Any]
    accepted: bool


def say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)


def drive(drives: Path, seed: int, seconds: float, scenario: str = "urban-car") -> Path:
    """Simulate drive ``seed`` of ``scenario`` into ``drives/s{seed}`` unless it exists.

    ``drives`` is then a data folder (``<vehicle>/<log>.mcap``) the trainer's commands read.
    Returns the MCAP path.
    """
    folder = drives / f"s{seed}"
    mcap = folder / f"{scenario}-s{seed}-000.mcap"
    if mcap.is_file():
        return mcap
    tmp = drives / f".s{seed}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    cmd = [VISC, "sim", "--scenario", scenario, "--seconds", str(seconds), "--seed",
           str(seed), "--no-depth", "--out", str(tmp)]  # fmt: skip
    say(" ".join(cmd))
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    folder.mkdir(parents=True, exist_ok=True)
    (vehicle,) = list(tmp.iterdir())  # one drive: one vehicle folder (sim-car-000, ...)
    # Benchmark scratch, no fsync: a drive a power cut tears is simulated again after deleting it.
    for f in sorted(vehicle.iterdir(), key=lambda p: p.suffix == ".mcap"):
        f.rename(folder / f.name)  # the MCAP last: its presence marks the drive as done
    shutil.rmtree(tmp)
    return mcap


def weights_of(network: RadarFlowNet) -> Weights:
    """A detached float copy of ``network``'s state dict as arrays."""
    return {k: v.detach().numpy().copy() for k, v in network.state_dict().items()}


def network_with(config_from: RadarFlowNet, weights: Mapping[str, np.ndarray]) -> RadarFlowNet:
    """A network of ``config_from``'s architecture holding ``weights``."""
    net = build_model(config_from.config)
    net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
    return net.eval()


def write_aggregate(
    run: Path, like: RadarFlowNet, merged: Mapping[str, np.ndarray], data: dict[str, Any]
) -> None:
    """The aggregate as a ``best`` checkpoint, as the round runner writes its candidate."""
    model = network_with(like, merged)
    save_checkpoint(
        run, "best", model, torch.optim.Adam(model.parameters()),
        {"model_config": like.config.to_dict(), "train_config": {"supervision": "federated"},
         "step": 0, "val_loss": None, "data": data},
    )  # fmt: skip


def cached_update(
    folder: Path, vehicle: str, train: Callable[[], tuple[Weights, dict[str, Any]]]
) -> tuple[VehicleUpdate, dict[str, Any]]:
    """A vehicle's update read back from ``folder``, or made by ``train`` and kept there.

    ``train`` returns the weights and the facts (a JSON object with at least ``n_pairs``).
    """
    weights_path = folder / f"{vehicle}.safetensors"
    facts_path = folder / f"{vehicle}.json"
    if weights_path.is_file() and facts_path.is_file():
        facts = json.loads(facts_path.read_text())
        weights = load_update(weights_path.read_bytes(), str(weights_path))
        return VehicleUpdate(vehicle, int(facts["n_pairs"]), weights), facts
    weights, facts = train()
    folder.mkdir(parents=True, exist_ok=True)
    write_atomic(weights_path, dump_update(weights))
    write_text_atomic(facts_path, json.dumps(facts, indent=2) + "\n")  # last: marks it done
    return VehicleUpdate(vehicle, int(facts["n_pairs"]), weights), facts


def lself_update(
    folder: Path,
    round_id: str,
    vehicle: str,
    network: RadarFlowNet,
    pairs: list[RadarPair],
    rules: RoundRules,
    lr: float,
) -> tuple[VehicleUpdate, dict[str, Any]]:
    """A vehicle's radar-only L_self update (the edge's ``train_locally``), cached in ``folder``."""

    def train() -> tuple[Weights, dict[str, Any]]:
        plan = TrainingPlan(rules.local_steps, lr, rules.batch_pairs, rules.min_pairs,
                            seed=round_seed(round_id, vehicle), threads=1)  # fmt: skip
        update = train_locally(network, pairs, plan)
        say(f"{round_id} {vehicle}: {update.n_pairs} pairs, L_self {update.loss_before:.4f} -> "
            f"{update.loss_after:.4f} in {update.seconds:.1f}s")  # fmt: skip
        facts = {"vehicle": vehicle, "round": round_id, "n_pairs": update.n_pairs,
                 "steps": update.steps, "learning_rate": lr, "loss_before": update.loss_before,
                 "loss_after": update.loss_after, "seconds": round(update.seconds, 2)}  # fmt: skip
        return {k: v.numpy() for k, v in update.state.items()}, facts

    return cached_update(folder, vehicle, train)


def fedavg_with(rules: RoundRules) -> Combine:
    """FedAvg under ``rules`` (``max_pairs`` cap, outlier factor) as a round's combiner."""

    def combine(
        _round: str, current: Weights, updates: list[VehicleUpdate]
    ) -> tuple[Weights, dict[str, Any]]:
        merged, agg = fedavg(current, updates, rules.max_delta_norm, max_pairs=rules.max_pairs,
                             outlier_factor=rules.outlier_factor)  # fmt: skip
        return merged, agg.to_dict()

    return combine


def aggregate_with(rules: RoundRules) -> Combine:
    """The round runner's aggregate under ``rules`` (its AggregationRule, ``max_pairs`` cap)."""

    def combine(
        _round: str, current: Weights, updates: list[VehicleUpdate]
    ) -> tuple[Weights, dict[str, Any]]:
        merged, agg = aggregate(current, updates, rules.max_delta_norm, rules.aggregation,
                                max_pairs=rules.max_pairs)  # fmt: skip
        return merged, agg.to_dict()

    return combine


#: The round whose vehicles the worker processes of :func:`answers` train: (round id, its
#: base, the local step). Set before the pool forks, so the workers inherit it (nothing pickled).
_ROUND: tuple[str, RadarFlowNet, LocalStep] | None = None


def _answer(vehicle: str) -> tuple[VehicleUpdate, dict[str, Any]]:
    if _ROUND is None:
        raise RuntimeError("answers() sets the round before its workers fork")
    round_id, network, local = _ROUND
    return local(round_id, vehicle, network)


def answers(
    round_id: str, network: RadarFlowNet, vehicles: list[str], local: LocalStep, jobs: int = 1
) -> list[tuple[VehicleUpdate, dict[str, Any]]]:
    """Each vehicle's answer to the round, in ``vehicles``' order, ``jobs`` vehicles at a time.

    With ``jobs`` > 1 the vehicles train in forked processes (one thread each): the updates are
    the same as one at a time, since a vehicle's training reads no state another one leaves
    (its batches come from its own seeded shuffle) and each caches its own files.
    """
    if jobs <= 1 or len(vehicles) <= 1:
        return [local(round_id, vehicle, network) for vehicle in vehicles]
    global _ROUND
    _ROUND = (round_id, network, local)
    try:
        with multiprocessing.get_context("fork").Pool(min(jobs, len(vehicles))) as pool:
            return pool.map(_answer, vehicles, chunksize=1)
    finally:
        _ROUND = None


def run_rounds(
    work: Path,
    prefix: str,
    rounds: int,
    base: RadarFlowNet,
    vehicles: list[str],
    local: LocalStep,
    combine: Combine,
    accept: Accept | None = None,
    jobs: int = 1,
) -> list[RoundOutcome]:
    """``rounds`` rounds ``{prefix}-r{k}``, each from the latest accepted aggregate (or the base).

    Each vehicle answers with ``local`` (``jobs`` at a time, :func:`answers`), ``combine``
    makes the aggregate, written as a ``best``
    checkpoint in ``WORK/runs/{round}`` with ``round.json`` beside it. ``accept`` (default: every
    round) decides whether the aggregate is the next round's base, as a gate's promotion does.
    """
    out = []
    current = weights_of(base)
    for k in range(1, rounds + 1):
        round_id = f"{prefix}-r{k}"
        run = work / "runs" / round_id
        summary_path = run / "round.json"
        if (run / "best.json").is_file() and summary_path.is_file():
            summary = json.loads(summary_path.read_text())
        else:
            network = network_with(base, current)
            answered = answers(round_id, network, vehicles, local, jobs)
            merged, agg = combine(round_id, current, [u for u, _ in answered])
            summary = {"round": round_id, "aggregate": agg, "vehicles": [f for _, f in answered]}
            write_aggregate(run, base, merged,
                            {"federated_round": round_id, "pairs": agg.get("pairs")})  # fmt: skip
            summary_path.write_text(json.dumps(summary, indent=2) + "\n")
            say(f"{round_id}: {json.dumps(agg)[:300]}")
        accepted = accept is None or accept(round_id, run)
        if accepted:
            model, _ = load_model(run)
            current = weights_of(model)
        out.append(RoundOutcome(round_id, run, summary, accepted))
    return out


def compare(out: Path, rows: list[tuple[str, Path]], eval_data: Path) -> dict[str, Any]:
    """One ``visc eval flow --compare`` of every row into ``out`` (skipped when it matches)."""
    report = out / "eval.json"
    names = [name for name, _ in rows]
    if report.is_file():
        doc: dict[str, Any] = json.loads(report.read_text())
        if doc.get("order") == names:
            return doc
    cmd = [VISC, "eval", "flow", "--data", str(eval_data), "--no-baseline", "--out", str(out),
           "--compare", *(f"{name}={path}" for name, path in rows)]  # fmt: skip
    say(" ".join(cmd))
    subprocess.run(cmd, check=True)
    result: dict[str, Any] = json.loads(report.read_text())
    return result
