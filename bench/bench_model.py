"""Latency and training throughput of the radar scene-flow model on the CPU, two side by side.

    .venv/bin/python bench/bench_model.py                      # today's default, 1 thread
    .venv/bin/python bench/bench_model.py --feat-dim 96 --cost-k 24   # default vs a candidate
    .venv/bin/python bench/bench_model.py --threads 4 --train-batch 16
    .venv/bin/python bench/bench_model.py --rigid-prior doppler   # default vs its Doppler prior
    .venv/bin/python bench/bench_model.py --rigid-prior checked   # default vs the checked prior
    .venv/bin/python bench/bench_model.py --refined   # default vs issue 17's inference setting

The plain default :class:`~radarflow.model.ModelConfig` (the 49,028-parameter network without
prior or refinement: issue 17's reference, "today's default configuration") is always measured
as ``default``; ``visc train flow`` builds its runs under ``--refined``'s setting by default since
effd977 (``trainer.training.INFERENCE``), so ``--refined`` alone times what a run trained at
the defaults costs against that reference. Any of ``--hidden``,
``--feat-dim``, ``--cost-k``, ``--local-k``, ``--encoder-k`` / ``--encoder-radius`` (one entry
per encoder scale, so their length is the encoder's depth), ``--rigid-prior`` makes a candidate
that differs from the default in those fields; ``--refined`` puts the candidate (the default
when no other flag is given) under :func:`radarflow.model.refined_inference` (the
Doppler-refined rigid fit and the checked-radial prior; same weights); both are timed in one
run, interleaved repeat by repeat so that load from other processes falls on both alike, and the
candidate/default ratios are printed.

Inference: median wall time of one frame pair (batch 1) under ``torch.inference_mode``, after a
warm-up, for each point count, and the median CPU time of the calling thread (which leaves out
time the OS gave to other processes: the better figure on a shared machine). Training: frame
pairs per second of full steps (forward, the whole objective without L_opt, backward, Adam) on
batches of ``--train-batch`` pairs (``--train-steps 0`` skips it). Clouds are radar-like (2-60 m
range, ±60° azimuth, ±10° elevation, the Doppler of a radar driving 10 m/s forward); timing
depends little on content (the Doppler prior's yaw search a little: it aligns the inliers).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import time
from collections.abc import Sequence
from typing import Any

import torch

from radarflow.losses import SupervisionTargets, VISCObjective
from radarflow.model import ModelConfig, build_model, count_parameters, refined_inference

# Candidate flags: ModelConfig field -> (type, nargs).
KNOBS: dict[str, tuple[type, str | None]] = {
    "hidden": (int, None),
    "feat_dim": (int, None),
    "cost_k": (int, None),
    "local_k": (int, None),
    "encoder_k": (int, "+"),
    "encoder_radius": (float, "+"),
    "rigid_prior": (str, None),
}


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


def _summary(n: int, times: list[float], cpu: list[float]) -> dict[str, Any]:
    times = sorted(times)
    return {
        "points": n,
        "median_ms": 1e3 * statistics.median(times),
        "p90_ms": 1e3 * times[int(0.9 * (len(times) - 1))],
        "min_ms": 1e3 * times[0],
        # CPU time of this thread: excludes time the OS gave to other processes.
        "median_cpu_ms": 1e3 * statistics.median(cpu),
    }


def inference_latency(
    models: Sequence[torch.nn.Module], n: int, repeats: int, g: torch.Generator
) -> list[dict[str, Any]]:
    """Per model, latency on the same pair; the models take turns within every repeat."""
    pc1 = radar_cloud(1, n, g)
    pc2 = moved(pc1, g)
    times: list[list[float]] = [[] for _ in models]
    cpu: list[list[float]] = [[] for _ in models]
    with torch.inference_mode():
        for model in models:
            for _ in range(10):
                model(pc1, pc2)
        for _ in range(repeats):
            for i, model in enumerate(models):
                start, start_cpu = time.perf_counter(), time.thread_time()
                model(pc1, pc2)
                times[i].append(time.perf_counter() - start)
                cpu[i].append(time.thread_time() - start_cpu)
    return [_summary(n, t, c) for t, c in zip(times, cpu, strict=True)]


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


def candidate(args: argparse.Namespace) -> ModelConfig | None:
    """The default with the fields given by flags changed, or None when no flag was given."""
    changes: dict[str, Any] = {}
    for name, (_, nargs) in KNOBS.items():
        value = getattr(args, name)
        if value is not None:
            changes[name] = tuple(value) if nargs else value
    if not changes and not args.refined:
        return None
    base = ModelConfig()
    if "encoder_k" in changes and "encoder_radius" not in changes:
        # A depth change without radii: continue the default's doubling radii.
        depth = len(changes["encoder_k"])
        changes["encoder_radius"] = tuple(base.encoder_radius[0] * 2**i for i in range(depth))
    config = dataclasses.replace(base, **changes)
    return refined_inference(config) if args.refined else config


def differences(config: ModelConfig) -> str:
    """``field=value`` for every field where ``config`` differs from the default."""
    base = ModelConfig()
    diff = [
        f"{f.name}={getattr(config, f.name)}"
        for f in dataclasses.fields(config)
        if getattr(config, f.name) != getattr(base, f.name)
    ]
    return ", ".join(diff) or "the default"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="+", default=[256, 512])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--train-batch", type=int, default=8)
    parser.add_argument("--train-points", type=int, default=256)
    parser.add_argument("--train-steps", type=int, default=10, help="0: no training figure")
    for name, (kind, nargs) in KNOBS.items():
        parser.add_argument(
            "--" + name.replace("_", "-"), type=kind, nargs=nargs, help="candidate's " + name
        )
    parser.add_argument(
        "--refined", action="store_true", help="candidate under issue 17's inference setting"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    configs = {"default": ModelConfig()}
    other = candidate(args)
    if other is not None:
        configs["candidate"] = other
    models = [build_model(c).eval() for c in configs.values()]
    by_points = [inference_latency(models, n, args.repeats, g) for n in args.points]
    rows: dict[str, Any] = {}
    for i, (name, config) in enumerate(configs.items()):
        rows[name] = {
            "config": config.to_dict(),
            "differs": differences(config),
            "parameters": count_parameters(models[i]),
            "inference": [per_model[i] for per_model in by_points],
        }
        if args.train_steps > 0:
            rows[name]["training"] = training_throughput(
                config, args.train_points, args.train_batch, args.train_steps, g
            )
    report: dict[str, Any] = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "models": rows,
    }
    if "candidate" in rows:
        base, cand = rows["default"], rows["candidate"]
        report["ratio"] = {
            "parameters": cand["parameters"] / base["parameters"],
            "inference": [
                {
                    "points": b["points"],
                    "median": c["median_ms"] / b["median_ms"],
                    "median_cpu": c["median_cpu_ms"] / b["median_cpu_ms"],
                }
                for b, c in zip(base["inference"], cand["inference"], strict=True)
            ],
        }
    if args.json:
        print(json.dumps(report))
        return
    print(f"torch {report['torch']}, {report['threads']} thread(s)")
    for name, row in rows.items():
        print(f"{name} ({row['differs']}): {row['parameters']} parameters")
        for r in row["inference"]:
            print(
                f"  inference {r['points']:4d} points: median {r['median_ms']:.2f} ms, "
                f"p90 {r['p90_ms']:.2f} ms, min {r['min_ms']:.2f} ms, "
                f"median CPU {r['median_cpu_ms']:.2f} ms"
            )
        if "training" in row:
            tr = row["training"]
            print(
                f"  training {tr['batch']} x {tr['points']} points: {tr['step_ms']:.1f} ms/step, "
                f"{tr['pairs_per_s']:.1f} pairs/s"
            )
    if "ratio" in report:
        ratio = report["ratio"]
        print(f"candidate / default: parameters {ratio['parameters']:.2f}x")
        for r in ratio["inference"]:
            print(
                f"  {r['points']:4d} points: median latency {r['median']:.2f}x, "
                f"median CPU {r['median_cpu']:.2f}x"
            )


if __name__ == "__main__":
    main()
