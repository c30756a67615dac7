"""Does a federated round help or hurt the fleet model on held-out drives? Resumable.

``OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/bench_fed_accuracy.py
--base /tmp/flowh/work/runs/clear/visc --eval-data /tmp/flowh/work/clear/eval --work /tmp/fedacc
--arms default:1:3 lr10:10:1 lr0.1:0.1:3 --control
--reference "self (RaFlow L_self)=/tmp/flowh/work/runs/clear/self"``

1. simulates one drive per vehicle (``visc sim --scenario urban-car --seconds S --seed SEED``,
   seeds 401-404 by default), disjoint from the training (101-106) and evaluation (201-203)
   seeds of the flow tables;
2. for every arm (``NAME:LR_FACTOR:ROUNDS``; default ``default:1:3`` and ``lr10:10:1``) runs
   ROUNDS successive rounds, each from the previous aggregate: every vehicle fine-tunes the
   round's base on the radar pairs of its own drive (:func:`edge_agent.radar_frames.log_pairs`,
   at most ``max_pairs``) with :func:`edge_agent.local_training.train_locally` under
   :class:`trainer.federated.RoundRules`' defaults (the learning rate times LR_FACTOR) and the
   edge's seed (:func:`edge_agent.federated.round_seed`), then
   :func:`trainer.federated.fedavg` averages them (``max_pairs`` cap, outlier factor) and the
   aggregate is written as a ``best`` checkpoint (``trainer.training.save_checkpoint``, the
   writer the round runner uses) that ``visc eval flow --model`` loads;
3. with ``--control``, adds the base moved in a random direction by as much as the first
   aggregate moved it, tensor by tensor (is it the direction or the size of the step?);
4. scores the base, every aggregate, the control and the ``--reference`` models in ONE
   ``visc eval flow --compare ... --out WORK/eval`` run on the held-out drives;
5. adds the mean L_self on the held-out pairs (:func:`edge_agent.local_training.mean_loss`, the
   figure the vehicles minimise) and the gate's verdict
   (:func:`trainer.publishing.decide`, the default rule: ``epe_m``, no regression) against the
   base as the latest promoted model, and writes ``WORK/results.md``.

Every step is skipped when its output exists (drives, each vehicle's update, each aggregate,
the comparison), so a stopped run resumes. Training runs in this process on one thread.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from fed_steps import (
    RoundOutcome,
    compare,
    drive,
    fedavg_with,
    lself_update,
    run_rounds,
    say,
    write_aggregate,
)

from edge_agent.local_training import mean_loss
from edge_agent.radar_frames import RadarPair, log_pairs
from radarflow.losses import SelfSupervisedLoss
from radarflow.model import RadarFlowNet
from shared.catalog import ModelRecord, ModelState
from shared.logs import TopicNames
from trainer.data import find_logs
from trainer.federated import RoundRules, VehicleUpdate
from trainer.publishing import GateRule, decide
from trainer.training import load_model


@dataclass(frozen=True)
class Arm:
    """One sequence of rounds: its name, learning-rate factor and number of rounds."""

    name: str
    lr_factor: float
    rounds: int

    @classmethod
    def parse(cls, text: str) -> Arm:
        name, factor, rounds = text.split(":")
        return cls(name, float(factor), int(rounds))


def run_arm(
    work: Path,
    arm: Arm,
    base: RadarFlowNet,
    vehicles: dict[str, list[RadarPair]],
    rules: RoundRules,
) -> list[RoundOutcome]:
    """The arm's rounds, each from the previous aggregate."""
    lr = rules.learning_rate * arm.lr_factor

    def local(round_id: str, vehicle: str, network: RadarFlowNet) -> tuple[VehicleUpdate, Any]:
        return lself_update(work / "updates" / round_id, round_id, vehicle, network,
                            vehicles[vehicle], rules, lr)  # fmt: skip

    return run_rounds(work, f"fedacc-{arm.name}", arm.rounds, base, list(vehicles), local,
                      fedavg_with(rules))  # fmt: skip


def random_control(work: Path, base: RadarFlowNet, like: Path, seed: int = 0) -> Path:
    """The base moved in a random direction, tensor by tensor as far as ``like`` moved it.

    Tells the direction L_self pushes the weights apart from the size of the step: each tensor
    gets seeded Gaussian noise scaled to the L2 norm of that tensor's delta in ``like``.
    """
    run = work / "runs" / "random-control"
    if (run / "best.json").is_file():
        return run
    rng = np.random.default_rng(seed)
    moved, _ = load_model(like)
    theirs = moved.state_dict()
    merged = {}
    for k, v in base.state_dict().items():
        ref = v.detach().numpy().astype(np.float64)
        size = float(np.linalg.norm(theirs[k].detach().numpy().astype(np.float64) - ref))
        noise = rng.standard_normal(ref.shape)
        norm = float(np.linalg.norm(noise))
        merged[k] = (ref + noise * (size / norm if norm > 0 else 0.0)).astype(np.float32)
    write_aggregate(run, base, merged, {"random_control_of": str(like), "seed": seed})
    say(f"random control of {like}: {run}")
    return run


def eval_radar_pairs(eval_data: Path) -> list[RadarPair]:
    """The held-out drives' radar pairs as the vehicles' loss sees them."""
    radar = TopicNames().radar
    return [p for files in find_logs(eval_data) for p in log_pairs(files.mcap, radar)]


def table(
    doc: dict[str, Any],
    l_self: dict[str, float],
    rounds: dict[str, dict[str, Any]],
    base_name: str,
) -> str:
    """The Markdown table: harness figures, held-out L_self, delta norm, gate verdict."""
    methods = doc["methods"]
    base_metrics = methods[base_name]
    latest = ModelRecord("radar-flow", "base", ModelState.PROMOTED, "0" * 64, "", base_metrics,
                         {}, 0.0, 0.0)  # fmt: skip
    head = (
        "| model | EPE m | EPE static | EPE dyn | AccS | AccR | RTE m | RAE ° | mIoU "
        "| L_self held-out | vehicles' L_self before → after | Δ norm | gate vs base |"
    )
    lines = [head, "|" + " --- |" + " ---: |" * 12]
    keys = ("epe_m", "epe_static_m", "epe_dynamic_m", "acc_s", "acc_r", "rte_m", "rae_deg",
            "miou")  # fmt: skip
    for name in doc["order"]:
        m = methods[name]
        cells = [f"{m[k]:.3f}" for k in keys] + [f"{l_self[name]:.4f}"]
        summary = rounds.get(name)
        if summary is None:
            cells += ["–", "–", "–" if name != base_name else "(latest promoted)"]
        else:
            v = summary["vehicles"]
            before = float(np.mean([f["loss_before"] for f in v]))
            after = float(np.mean([f["loss_after"] for f in v]))
            verdict = decide(GateRule(), m, latest)
            cells += [f"{before:.4f} → {after:.4f}", f"{summary['aggregate']['delta_norm']:.3f}",
                      "pass" if verdict.passed else "reject"]  # fmt: skip
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--base", type=Path, required=True, help="run folder of the base model")
    parser.add_argument("--base-name", default="VISC base", help="the base's row name")
    parser.add_argument("--reference", nargs="*", default=[], metavar="NAME=RUN",
                        help="other models to score beside them, e.g. the `self` run")  # fmt: skip
    parser.add_argument("--control", action="store_true",
                        help="add a random-direction row: the base moved by Gaussian noise "
                        "with the first aggregate's per-tensor delta norms")  # fmt: skip
    parser.add_argument("--eval-data", type=Path, required=True, help="held-out drives, .gt.npz")
    parser.add_argument("--work", type=Path, default=Path("/tmp/fedacc"))
    parser.add_argument("--drives", type=Path, help="vehicle drives (default WORK/drives)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[401, 402, 403, 404])
    parser.add_argument("--seconds", type=float, default=12.0, help="each vehicle's drive")
    parser.add_argument("--arms", nargs="+", default=["default:1:3", "lr10:10:1"],
                        help="NAME:LR_FACTOR:ROUNDS")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    rules = RoundRules()
    say(f"round rules: {rules}")
    vehicles: dict[str, list[RadarPair]] = {}
    radar = TopicNames().radar
    drives: Path = args.drives or work / "drives"
    for seed in args.seeds:
        pairs = log_pairs(drive(drives, seed, args.seconds), radar)[: rules.max_pairs]
        if len(pairs) < rules.min_pairs:
            raise SystemExit(f"drive s{seed}: {len(pairs)} pairs < min_pairs {rules.min_pairs}")
        vehicles[f"car-{seed}"] = pairs
    say("pairs per vehicle: " + ", ".join(f"{v} {len(p)}" for v, p in vehicles.items()))
    base, _ = load_model(args.base)
    base_name: str = args.base_name
    rows: list[tuple[str, Path]] = [(base_name, args.base)]
    rounds: dict[str, dict[str, Any]] = {}
    for arm in map(Arm.parse, args.arms):
        for k, outcome in enumerate(run_arm(work, arm, base, vehicles, rules), start=1):
            name = f"fed {arm.name} r{k}"
            rows.append((name, outcome.run))
            rounds[name] = outcome.summary
    if args.control:
        first = rows[1]
        rows.append((f"random, as {first[0]}", random_control(work, base, first[1])))
    for item in args.reference:
        name, _, path = item.partition("=")
        rows.append((name, Path(path)))
    doc = compare(work / "eval", rows, args.eval_data)
    held_out = eval_radar_pairs(args.eval_data)
    loss = SelfSupervisedLoss()
    l_self = {name: mean_loss(load_model(path)[0], loss, held_out) for name, path in rows}
    text = table(doc, l_self, rounds, base_name)
    text += (f"\n{doc['methods'][base_name]['pairs']} evaluation pairs ({args.eval_data}); "
             f"L_self over {len(held_out)} held-out radar pairs; vehicles "
             + ", ".join(f"{v} ({len(p)} pairs)" for v, p in vehicles.items())
             + f"; rules {rules}\n")  # fmt: skip
    (work / "results.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(main())
