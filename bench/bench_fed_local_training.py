"""How long a vehicle's local training for a federated round takes on the CPU.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_fed_local_training.py
    .venv/bin/python bench/bench_fed_local_training.py --pairs 64 256 --steps 50 --threads 1

Simulates an urban drive (``--seconds``, seeded), reads its radar frame pairs as the edge agent
does (:func:`edge_agent.radar_frames.log_pairs`) and runs :func:`edge_agent.local_training.
train_locally` on the default 49 k-parameter model with ``visc train round``'s default rules
(50 steps, batches of 4 pairs, learning rate 1e-4) for each pair count. Prints one JSON line per
count: the whole call's wall time, one L_self pass over the pairs (the call makes two: before
and after), the loss before and after, and the thread CPU time (less sensitive to other load).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from edge_agent.local_training import TrainingPlan, mean_loss, train_locally
from edge_agent.radar_frames import log_pairs
from radarflow.losses import SelfSupervisedLoss
from radarflow.model import build_model, count_parameters
from shared.logs import TopicNames
from sim import make_config, simulate_drive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated drive length")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--pairs", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--batch-pairs", type=int, default=4)
    parser.add_argument("--learning-rate", type=float, default=1e-4)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        config = make_config(scenario="urban-car", seconds=args.seconds, seed=args.seed)
        drive = simulate_drive(config, Path(tmp))
        pairs = log_pairs(drive.mcap, TopicNames().radar)
    torch.manual_seed(0)
    network = build_model()
    for m in args.pairs:
        chosen = pairs[:m]
        started = time.perf_counter()
        mean_loss(network, SelfSupervisedLoss(), chosen)
        one_pass = time.perf_counter() - started
        plan = TrainingPlan(args.steps, args.learning_rate, args.batch_pairs, threads=args.threads)
        cpu = time.thread_time()
        update = train_locally(network, chosen, plan)
        doc = {
            "params": count_parameters(network),
            "pairs": len(chosen),
            "mean_points": round(sum(len(p.pc1) for p in chosen) / len(chosen), 1),
            "steps": args.steps,
            "batch_pairs": args.batch_pairs,
            "threads": args.threads,
            "wall_s": round(update.seconds, 2),
            "thread_cpu_s": round(time.thread_time() - cpu, 2),
            "loss_pass_s": round(one_pass, 2),
            "loss_before": round(update.loss_before, 4),
            "loss_after": round(update.loss_after, 4),
        }
        print(json.dumps(doc), flush=True)


if __name__ == "__main__":
    main()
