"""How long a vehicle's local training for a federated round takes on the CPU.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_fed_local_training.py
    .venv/bin/python bench/bench_fed_local_training.py --pairs 64 256 --steps 50 --threads 1
    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_fed_local_training.py --objective visc

Simulates an urban drive (``--seconds``, seeded), reads its radar frame pairs as the edge agent
does (:func:`edge_agent.radar_frames.log_pairs`) and runs :func:`edge_agent.local_training.
train_locally` on the default 49 k-parameter model with ``visc train round``'s default rules
(50 steps, batches of 4 pairs, learning rate 1e-4) for each pair count. Prints one JSON line per
count: the whole call's wall time, one L_self pass over the pairs (the call makes two: before
and after), the loss before and after, and the thread CPU time (less sensitive to other load).

``--objective visc`` times a VISC round's local training instead: the drive is labelled with the
labeler library (:func:`supervision.label_log`, its default settings, on the simulator's truth
trajectory so that the odometry's cost stays out: labelling is timed by edge labelling's own
figures), the shard written to a file, and :func:`edge_agent.local_visc.visc_update_from_shards`
run on it (one pass here is the VISC objective's, each term's mean after training printed too).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from edge_agent.local_training import LocalUpdate, TrainingPlan, mean_loss, train_locally
from edge_agent.local_visc import mean_terms, read_shard_samples, visc_update_from_shards
from edge_agent.radar_frames import log_pairs
from radarflow.losses import SelfSupervisedLoss, VISCObjective
from radarflow.model import RadarFlowNet, build_model, count_parameters
from shared.geometry import quat_to_rot, se3
from shared.labels import write_shard
from shared.logs import TopicNames
from shared.truth import load_truth
from sim import make_config, simulate_drive
from supervision import SupervisionConfig, Trajectory, label_log


def _label(mcap: Path, truth: Path, out: Path) -> Path:
    """The drive's label shard (the labeler library on the truth trajectory), written to ``out``."""
    gt = load_truth(truth)
    trajectory = Trajectory(gt["body_t_ns"], se3(quat_to_rot(gt["body_quaternion"]),
                                                 gt["body_position"]), source="truth")  # fmt: skip
    return write_shard(out, label_log(mcap, trajectory, SupervisionConfig()))


def _one_pass(network: RadarFlowNet, chosen: list, shard: Path | None) -> tuple[float, float]:
    """Seconds of one loss pass over the training pairs (no gradient), and their mean points."""
    started = time.perf_counter()
    if shard is None:
        mean_loss(network, SelfSupervisedLoss(), chosen)
        points = [len(p.pc1) for p in chosen]
    else:
        samples = read_shard_samples([shard], len(chosen)).samples
        started = time.perf_counter()
        mean_terms(network, VISCObjective(), samples)
        points = [len(s.pc1) for s in samples]
    return time.perf_counter() - started, sum(points) / max(len(points), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated drive length")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--pairs", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--batch-pairs", type=int, default=4)
    parser.add_argument("--learning-rate", type=float, default=1e-4)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--objective", choices=("self", "visc"), default="self")
    parser.add_argument("--proximal-mu", type=float, default=0.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        config = make_config(scenario="urban-car", seconds=args.seconds, seed=args.seed)
        drive = simulate_drive(config, Path(tmp))
        pairs = log_pairs(drive.mcap, TopicNames().radar)
        shard = (_label(drive.mcap, drive.truth, Path(tmp) / "drive.labels.npz")
                 if args.objective == "visc" else None)  # fmt: skip
        torch.manual_seed(0)
        network = build_model()
        for m in args.pairs:
            _run(args, network, pairs[:m], shard)


def _run(args: argparse.Namespace, network: RadarFlowNet, chosen: list, shard: Path | None) -> None:
    """Time one local training on ``chosen`` radar pairs (or the shard's first as many pairs)."""
    plan = TrainingPlan(args.steps, args.learning_rate, args.batch_pairs, threads=args.threads,
                        proximal_mu=args.proximal_mu)  # fmt: skip
    one_pass, mean_points = _one_pass(network, chosen, shard)
    cpu = time.thread_time()
    update: LocalUpdate = (
        train_locally(network, chosen, plan) if shard is None
        else visc_update_from_shards(network, [shard], plan, max_pairs=len(chosen))
    )  # fmt: skip
    doc = {
        "objective": args.objective,
        "proximal_mu": args.proximal_mu,
        "params": count_parameters(network),
        "pairs": update.n_pairs,
        "mean_points": round(mean_points, 1),
        "steps": args.steps,
        "batch_pairs": args.batch_pairs,
        "threads": args.threads,
        "wall_s": round(update.seconds, 2),
        "thread_cpu_s": round(time.thread_time() - cpu, 2),
        "loss_pass_s": round(one_pass, 2),
        "loss_before": round(update.loss_before, 4),
        "loss_after": round(update.loss_after, 4),
        "terms_after": {k: round(v, 4) for k, v in update.terms.items()},
        "labelled_share": None if update.quality is None else update.quality.labelled_share,
    }
    print(json.dumps(doc), flush=True)


if __name__ == "__main__":
    main()
