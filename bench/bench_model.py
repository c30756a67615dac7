"""Latency and training throughput of the radar scene-flow model on the CPU.

    .venv/bin/python bench/bench_model.py                 # 1 thread, 256 and 512 points
    .venv/bin/python bench/bench_model.py --threads 4 --train-batch 16

Inference: median wall time of one frame pair (batch 1) under ``torch.inference_mode``, after a
warm-up, for each point count, and the median CPU time of the calling thread (which leaves out
time the OS gave to other processes: the better figure on a shared machine). Training: frame
pairs per second of full steps (forward, the whole objective without L_opt, backward, Adam) on
batches of ``--train-batch`` pairs. Clouds are radar-like (2-60 m range, ±60° azimuth, ±10°
elevation); timing depends little on content.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from typing import Any

import torch

from radarflow.losses import SupervisionTargets, VISCObjective
from radarflow.model import ModelConfig, build_model, count_parameters


def radar_cloud(batch: int, n: int, g: torch.Generator) -> torch.Tensor:
    """Random points (batch, n, 5) with radar-like geometry, v_r and rcs."""
    rng = 2.0 + 58.0 * torch.rand(batch, n, generator=g)
    az = (torch.rand(batch, n, generator=g) - 0.5) * math.radians(120.0)
    el = (torch.rand(batch, n, generator=g) - 0.5) * math.radians(20.0)
    xyz = torch.stack(
        [
            rng * torch.cos(el) * torch.cos(az),
            rng * torch.cos(el) * torch.sin(az),
            rng * torch.sin(el),
        ],
        dim=-1,
    )
    v_r = -10.0 * torch.cos(az) + torch.randn(batch, n, generator=g)
    rcs = 5.0 * torch.randn(batch, n, generator=g)
    return torch.cat([xyz, v_r[..., None], rcs[..., None]], dim=-1)


def moved(pc: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """The cloud one frame later: 1 m closer, a little noise."""
    out = pc.clone()
    out[..., 0] -= 1.0
    out[..., :3] += 0.05 * torch.randn(out[..., :3].shape, generator=g)
    return out


def inference_latency(
    model: torch.nn.Module, n: int, repeats: int, g: torch.Generator
) -> dict[str, Any]:
    pc1 = radar_cloud(1, n, g)
    pc2 = moved(pc1, g)
    times, cpu = [], []
    with torch.inference_mode():
        for _ in range(10):
            model(pc1, pc2)
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.thread_time()
            model(pc1, pc2)
            times.append(time.perf_counter() - start)
            cpu.append(time.thread_time() - start_cpu)
    times.sort()
    return {
        "points": n,
        "median_ms": 1e3 * statistics.median(times),
        "p90_ms": 1e3 * times[int(0.9 * (len(times) - 1))],
        "min_ms": 1e3 * times[0],
        # CPU time of this thread: excludes time the OS gave to other processes.
        "median_cpu_ms": 1e3 * statistics.median(cpu),
    }


def training_throughput(
    config: ModelConfig, n: int, batch: int, steps: int, g: torch.Generator
) -> dict[str, Any]:
    model = build_model(config).train()
    objective = VISCObjective()
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    pc1 = radar_cloud(batch, n, g)
    pc2 = moved(pc1, g)
    dynamic = torch.rand(batch, n, generator=g) < 0.2
    targets = SupervisionTargets(
        dt=0.1,
        R=torch.eye(3).expand(batch, 3, 3),
        t=torch.tensor([-1.0, 0.0, 0.0]).expand(batch, 3),
        dynamic=dynamic,
        dyn_flow=pc2[..., :3] - pc1[..., :3],
        dyn_selected=dynamic,
    )

    def step() -> None:
        result = objective(model(pc1, pc2), pc1, pc2, targets)
        optimiser.zero_grad(set_to_none=True)
        result.total.backward()
        optimiser.step()

    for _ in range(3):
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    elapsed = time.perf_counter() - start
    return {
        "points": n,
        "batch": batch,
        "step_ms": 1e3 * elapsed / steps,
        "pairs_per_s": batch * steps / elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="+", default=[256, 512])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--train-batch", type=int, default=8)
    parser.add_argument("--train-points", type=int, default=256)
    parser.add_argument("--train-steps", type=int, default=10)
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    config = ModelConfig()
    model = build_model(config).eval()
    inference = [inference_latency(model, n, args.repeats, g) for n in args.points]
    training = training_throughput(config, args.train_points, args.train_batch, args.train_steps, g)
    report = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "parameters": count_parameters(model),
        "inference": inference,
        "training": training,
    }
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"torch {report['torch']}, {report['threads']} thread(s), {report['parameters']} parameters"
    )
    for row in inference:
        print(
            f"inference {row['points']:4d} points: median {row['median_ms']:.2f} ms, "
            f"p90 {row['p90_ms']:.2f} ms, min {row['min_ms']:.2f} ms, "
            f"median CPU {row['median_cpu_ms']:.2f} ms"
        )
    tr = training
    print(
        f"training {tr['batch']} x {tr['points']} points: {tr['step_ms']:.1f} ms/step, "
        f"{tr['pairs_per_s']:.1f} pairs/s"
    )


if __name__ == "__main__":
    main()
