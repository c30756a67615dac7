"""Does uploading by uncertainty pick better training data than uploading at random? Resumable.

``OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/bench_upload_selection.py --work DIR
[--quick]``

1. simulates a fleet pool of short segments whose conditions mix easy and hard
   (:data:`CONDITIONS`: urban-car or suburban-car, clear or smoke 0.5, dense or sparse traffic
   (``--dynamic-share`` 0.8 / 0.2), cycled over the seeds), the drives of the vehicle model and
   held-out evaluation drives of the same mix; every seed set is disjoint from every other
   bench's (pool 2001-2040, vehicle model 2101-2104, evaluation 2201-2208);
2. labels the vehicle and pool drives with ``visc label`` (VISC shards beside the logs);
3. trains the model the vehicles run (``visc train flow --supervision visc`` on the vehicle
   drives: four clear urban-car drives with dense traffic, the fleet's first model);
4. scores every pool segment under that model as the edge does
   (:func:`edge_agent.uncertainty.segment_uncertainty` on the log's radar pairs, ranked by
   :func:`edge_agent.uncertainty.uncertainty_score`);
5. chooses the budget's share of the pool (25 %) by that score and at random (``--draws``
   seeded draws), and keeps the whole pool as a reference;
6. trains ``visc train flow --supervision visc`` at its defaults with the same ``--steps`` on
   each choice (the uncertainty choice with ``--train-seeds`` seeds, random draw k with seed k);
7. scores every model in ONE ``visc eval flow --compare`` run on the held-out drives and writes
   ``DIR/results.md`` (mean and spread over seeds, what the score picked).

``--with-fleet-data`` also trains on the vehicle model's own drives plus each choice (what a
fleet that keeps its data would train on: the uploads add to what it has); ``--by-scenario``
adds one compare per scenario's held-out drives; ``--trained-only`` trains no more and scores
the runs that are done.

Every step is skipped when its output exists; a choice whose segment list changed (e.g. new
score scales) gets new run folders (their names carry the list's hash).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

VISC = str(Path(sys.executable).with_name("visc"))
SIM_VEHICLE = "sim-car-000"  # the folder visc sim writes one drive into
#: (scenario, smoke, dynamic share): the pool's segment k has condition k mod 8.
CONDITIONS: tuple[tuple[str, float, float], ...] = tuple(
    (scenario, smoke, dyn)
    for scenario in ("urban-car", "suburban-car")
    for smoke in (0.0, 0.5)
    for dyn in (0.8, 0.2)
)
VEHICLE_CONDITION = ("urban-car", 0.0, 0.8)
METRICS = (("epe_m", "EPE m"), ("epe_static_m", "EPE static"), ("epe_dynamic_m", "EPE moving"),
           ("acc_r", "AccR"))  # fmt: skip
TERMS = ("static_residual_m_s", "l_self", "dynamic_share", "ego_disagreement_m_s")


@dataclass(frozen=True)
class Plan:
    """Seeds, segment lengths and training budget of one run."""

    pool_seeds: tuple[int, ...]
    vehicle_seeds: tuple[int, ...]
    eval_seeds: tuple[int, ...]
    seconds: float
    steps: int
    share: float
    draws: int
    train_seeds: int


FULL = Plan(tuple(range(2001, 2041)), tuple(range(2101, 2105)), tuple(range(2201, 2209)),
            5.0, 200, 0.25, 3, 3)  # fmt: skip
QUICK = Plan(tuple(range(2001, 2009)), (2101, 2102), (2201,), 3.0, 4, 0.25, 2, 1)


@dataclass(frozen=True)
class Segment:
    """One simulated drive: its seed, condition and MCAP path."""

    seed: int
    scenario: str
    smoke: float
    dynamic_share: float
    mcap: Path

    @property
    def condition(self) -> str:
        traffic = "dense" if self.dynamic_share >= 0.5 else "sparse"
        return f"{self.scenario.split('-')[0]} {'smoke' if self.smoke else 'clear'} {traffic}"


def say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)


def heavy(cmd: list[str], log: Path | None = None) -> None:
    """Run ``cmd`` niced on one thread; its output to ``log`` (or nowhere)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    say(" ".join(cmd))
    full = ["nice", "-n", "5", *cmd]
    if log is None:
        subprocess.run(full, env=env, check=True, stdout=subprocess.DEVNULL)
        return
    with log.open("a") as out:
        subprocess.run(full, env=env, check=True, stdout=out, stderr=subprocess.STDOUT)


def drive(folder: Path, seed: int, condition: tuple[str, float, float], seconds: float) -> Segment:
    """Simulate one drive into ``folder/sim-car-000`` unless it exists."""
    scenario, smoke, dyn = condition
    mcap = folder / SIM_VEHICLE / f"{scenario}-s{seed}-000.mcap"
    if not mcap.is_file():
        tmp = folder / f".s{seed}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        heavy([VISC, "sim", "--scenario", scenario, "--seconds", str(seconds), "--seed",
               str(seed), "--smoke", str(smoke), "--dynamic-share", str(dyn), "--no-depth",
               "--out", str(tmp)])  # fmt: skip
        mcap.parent.mkdir(parents=True, exist_ok=True)
        # Benchmark scratch, no fsync: a drive a power cut tears is simulated again after
        # deleting it. The MCAP goes last: its presence marks the drive as done.
        for f in sorted((tmp / SIM_VEHICLE).iterdir(), key=lambda p: p.suffix == ".mcap"):
            f.rename(mcap.parent / f.name)
        shutil.rmtree(tmp)
    return Segment(seed, scenario, smoke, dyn, mcap)


def shard_of(mcap: Path) -> Path:
    return mcap.with_name(mcap.name.removesuffix(".mcap") + ".labels.npz")


def label(mcap: Path) -> None:
    """``visc label`` one drive unless its shard exists."""
    shard = shard_of(mcap)
    if shard.is_file():
        return
    tmp = shard.with_name(".tmp." + shard.name)
    heavy([VISC, "label", str(mcap), "--out", str(tmp), "--json"])
    tmp.rename(shard)


def trained(run: Path, steps: int) -> bool:
    """Whether ``run`` reached ``steps``."""
    last = run / "last.json"
    return last.is_file() and int(json.loads(last.read_text())["step"]) >= steps


def train(data: Path, run: Path, steps: int, seed: int) -> Path:
    """``visc train flow --supervision visc`` at its defaults but ``--steps``; skipped if done."""
    last = run / "last.json"
    if trained(run, steps):
        return run
    run.parent.mkdir(parents=True, exist_ok=True)
    cmd = [VISC, "train", "flow", "--data", str(data), "--supervision", "visc", "--out",
           str(run), "--steps", str(steps), "--seed", str(seed), "--device", "cpu",
           "--log-every", "25"]  # fmt: skip
    if last.is_file():
        cmd.append("--resume")
    heavy(cmd, run.with_suffix(".log"))
    return run


def score_pool(work: Path, pool: list[Segment], vehicle_run: Path) -> dict[str, dict[str, Any]]:
    """Each pool segment's uncertainty record under the vehicle model (cached in scores.json)."""
    path = work / "scores.json"
    if path.is_file():
        cached: dict[str, dict[str, Any]] = json.loads(path.read_text())
        if set(cached) == {s.mcap.name for s in pool}:
            return cached
    import torch

    from edge_agent.radar_frames import log_pairs
    from edge_agent.uncertainty import segment_uncertainty
    from shared.logs import TopicNames
    from trainer.training import load_model

    torch.set_num_threads(1)
    network, ckpt = load_model(vehicle_run)
    radar = TopicNames().radar
    out: dict[str, dict[str, Any]] = {}
    for seg in pool:
        record = segment_uncertainty(network, log_pairs(seg.mcap, radar), f"step-{ckpt.step}")
        if record is None:
            raise SystemExit(f"{seg.mcap}: no radar pair could be scored")
        out[seg.mcap.name] = record.model_dump()
        say(f"scored {seg.mcap.name} ({seg.condition}): {record.pairs} pairs, score "
            f"{record.score:.3f}")  # fmt: skip
    path.write_text(json.dumps(out, indent=2) + "\n")
    return out


def scores_of(records: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Each segment's upload score with the edge's current scales."""
    from edge_agent.uncertainty import SegmentUncertainty

    return {k: SegmentUncertainty.model_validate(v).score for k, v in records.items()}


def choose(pool: list[Segment], scores: dict[str, float], plan: Plan) -> dict[str, list[str]]:
    """Segment names per choice: ``uncertainty`` (highest scores), ``random-K``, ``pool``."""
    names = [s.mcap.name for s in pool]
    k = max(2, round(plan.share * len(names)))
    ranked = sorted(names, key=lambda n: (-scores[n], n))
    choices = {"uncertainty": sorted(ranked[:k])}
    for draw in range(plan.draws):
        picked = np.random.default_rng(draw).choice(len(names), size=k, replace=False)
        choices[f"random-{draw}"] = sorted(names[i] for i in picked)
    choices["pool"] = sorted(names)
    return choices


def jobs(choices: dict[str, list[str]], plan: Plan) -> list[tuple[str, int]]:
    """(choice, training seed) in the order they train: the uncertainty choice with seed 0,
    random draw k with seed k, the pool, then the uncertainty choice's other seeds (a run cut
    short still has the comparison the bench is for)."""
    first = [("uncertainty", 0), *((f"random-{k}", k) for k in range(plan.draws)), ("pool", 0)]
    return first + [("uncertainty", seed) for seed in range(1, plan.train_seeds)]


def data_folder(work: Path, name: str, mcaps: list[Path]) -> Path:
    """A training folder of links to the drives ``mcaps`` (MCAP, shard, truth), named by the
    hash of their file names."""
    digest = hashlib.sha256("\n".join(p.name for p in mcaps).encode()).hexdigest()[:8]
    folder = work / "choices" / f"{name}-{digest}"
    if not (folder / SIM_VEHICLE).is_dir():
        tmp = folder.with_name("." + folder.name)
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / SIM_VEHICLE).mkdir(parents=True)
        for mcap in mcaps:
            for src in (mcap, shard_of(mcap), mcap.with_name(mcap.name[:-5] + ".gt.npz")):
                (tmp / SIM_VEHICLE / src.name).symlink_to(src.resolve())
        tmp.rename(folder)
    return folder


def compare(
    work: Path, rows: list[tuple[str, Path]], eval_data: Path, report_name: str = "report"
) -> dict[str, Any]:
    """One ``visc eval flow --compare`` of every row (skipped when its report is current)."""
    out = work / report_name
    report = out / "eval.json"
    names = [name for name, _ in rows]
    newest = max((run / "best.json").stat().st_mtime for _, run in rows)
    if report.is_file() and report.stat().st_mtime > newest:
        doc: dict[str, Any] = json.loads(report.read_text())
        if doc.get("order") == names:
            return doc
    heavy([VISC, "eval", "flow", "--data", str(eval_data), "--no-baseline", "--out", str(out),
           "--compare", *(f"{name}={run}" for name, run in rows)],
          work / f"{report_name}.log")  # fmt: skip
    result: dict[str, Any] = json.loads(report.read_text())
    return result


def scenario_subset(eval_dir: Path, scenario: str) -> Path:
    """A folder of links to the held-out drives of one scenario (MCAP and truth)."""
    folder = eval_dir.with_name(f"{eval_dir.name}-{scenario}")
    if not (folder / SIM_VEHICLE).is_dir():
        tmp = folder.with_name("." + folder.name)
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / SIM_VEHICLE).mkdir(parents=True)
        for src in sorted((eval_dir / SIM_VEHICLE).glob(f"{scenario}-s*")):
            (tmp / SIM_VEHICLE / src.name).symlink_to(src.resolve())
        tmp.rename(folder)
    return folder


def by_scenario(docs: dict[str, dict[str, Any]], groups: dict[str, list[str]]) -> str:
    """EPE (all / moving) of each choice on each scenario's held-out drives."""
    lines = ["| choice | " + " | ".join(f"{s} EPE m | {s} EPE moving" for s in docs) + " |",
             "| --- |" + " ---: | ---: |" * len(docs)]  # fmt: skip
    for group, rows in groups.items():
        cells = []
        for doc in docs.values():
            m = doc["methods"]
            cells += [spread([m[r]["epe_m"] for r in rows]),
                      spread([m[r]["epe_dynamic_m"] for r in rows])]  # fmt: skip
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    pairs = ", ".join(f"{s} {next(iter(d['methods'].values()))['pairs']}" for s, d in docs.items())
    return "\n".join([*lines, "", f"Held-out pairs per scenario: {pairs}."]) + "\n"


def spread(values: list[float]) -> str:
    """``mean ± sd`` (sample sd; just the mean for one value)."""
    if len(values) == 1:
        return f"{values[0]:.4f}"
    return f"{np.mean(values):.4f} ± {np.std(values, ddof=1):.4f}"


def results(
    doc: dict[str, Any],
    groups: dict[str, list[str]],
    choices: dict[str, list[str]],
    pool: list[Segment],
    records: dict[str, dict[str, Any]],
    scores: dict[str, float],
) -> str:
    """The Markdown of the run: summary table, every row, and what each choice holds."""
    methods = doc["methods"]
    lines = ["| choice | models | " + " | ".join(h for _, h in METRICS) + " |",
             "| --- | ---: |" + " ---: |" * len(METRICS)]  # fmt: skip
    for group, rows in groups.items():
        cells = [spread([methods[r][k] for r in rows]) for k, _ in METRICS]
        lines.append(f"| {group} | {len(rows)} | " + " | ".join(cells) + " |")
    lines += ["", "| model | " + " | ".join(h for _, h in METRICS) + " |",
              "| --- |" + " ---: |" * len(METRICS)]  # fmt: skip
    for name in doc["order"]:
        lines.append(f"| {name} | " + " | ".join(f"{methods[name][k]:.4f}" for k, _ in METRICS)
                     + " |")  # fmt: skip
    by_name = {s.mcap.name: s for s in pool}
    conditions = sorted({s.condition for s in pool})
    lines += ["", "Segments per condition in each choice, and the mean of each term "
              "(vehicle model) over the choice:", "",
              "| choice | " + " | ".join(conditions) + " | score | " + " | ".join(TERMS) + " |",
              "| --- |" + " ---: |" * (len(conditions) + 1 + len(TERMS))]  # fmt: skip
    for name, segs in choices.items():
        counts = [sum(by_name[s].condition == c for s in segs) for c in conditions]
        terms = []
        for t in TERMS:
            vals = [records[s][t] for s in segs if records[s][t] is not None]
            terms.append(f"{np.mean(vals):.3f}" if vals else "–")
        lines.append(f"| {name} | " + " | ".join(map(str, counts))
                     + f" | {np.mean([scores[s] for s in segs]):.3f} | " + " | ".join(terms)
                     + " |")  # fmt: skip
    from edge_agent.uncertainty import SCORE_CLIP, SCORE_SCALES

    pairs = next(iter(methods.values()))["pairs"]
    scales = ", ".join(f"{k} {v:g}" for k, v in SCORE_SCALES.items())
    lines += ["", f"{pairs} held-out evaluation pairs; pool of {len(pool)} segments; score "
              f"scales {scales}, clip {SCORE_CLIP:g}."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--work", type=Path, required=True, help="drives, runs and the report")
    parser.add_argument("--quick", action="store_true", help="tiny drives and runs (smoke test)")
    parser.add_argument("--steps", type=int, help="optimiser steps per model (default 200)")
    parser.add_argument("--train-seeds", type=int, help="seeds of the uncertainty choice (3)")
    parser.add_argument("--until", choices=["label", "vehicle", "score", "train", "eval"],
                        default="eval")  # fmt: skip
    parser.add_argument("--by-scenario", action="store_true",
                        help="also score every model per scenario's held-out drives")  # fmt: skip
    parser.add_argument("--with-fleet-data", action="store_true",
                        help="also train on the vehicle drives + each choice")  # fmt: skip
    parser.add_argument("--trained-only", action="store_true",
                        help="train no more: score the runs already trained")  # fmt: skip
    args = parser.parse_args()
    plan = QUICK if args.quick else FULL
    if args.steps:
        plan = Plan(**{**plan.__dict__, "steps": args.steps})
    if args.train_seeds:
        plan = Plan(**{**plan.__dict__, "train_seeds": args.train_seeds})
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    vehicle = [drive(work / "vehicle", s, VEHICLE_CONDITION, plan.seconds)
               for s in plan.vehicle_seeds]  # fmt: skip
    pool = [drive(work / "pool", s, CONDITIONS[i % len(CONDITIONS)], plan.seconds)
            for i, s in enumerate(plan.pool_seeds)]  # fmt: skip
    for i, s in enumerate(plan.eval_seeds):
        drive(work / "eval", s, CONDITIONS[i % len(CONDITIONS)], plan.seconds)
    for seg in [*vehicle, *pool]:
        label(seg.mcap)
    if args.until == "label":
        return 0
    vehicle_run = train(work / "vehicle", work / "runs" / "vehicle", plan.steps, 0)
    if args.until == "vehicle":
        return 0
    records = score_pool(work, pool, vehicle_run)
    scores = scores_of(records)
    choices = choose(pool, scores, plan)
    (work / "choices.json").write_text(json.dumps(choices, indent=2) + "\n")
    if args.until == "score":
        return 0
    rows: list[tuple[str, Path]] = [("vehicle model", vehicle_run)]
    groups: dict[str, list[str]] = {}
    pool_dir = work / "pool" / SIM_VEHICLE
    todo = [(name, seed, False) for name, seed in jobs(choices, plan)]
    if args.with_fleet_data:  # the fleet's own drives (the vehicle model's) + each choice
        todo += [(name, seed, True) for name, seed in jobs(choices, plan) if name != "pool"]
    for name, seed, fleet in todo:
        mcaps = [pool_dir / seg for seg in choices[name]]
        row_name = f"fleet+{name}" if fleet else name
        if fleet:
            mcaps = [s.mcap for s in vehicle] + mcaps
        data = data_folder(work, row_name, mcaps)
        run = work / "runs" / f"{data.name}-t{seed}"
        if args.trained_only and not trained(run, plan.steps):
            say(f"left out {row_name} t{seed}: not trained (--trained-only)")
            continue
        train(data, run, plan.steps, seed)
        rows.append((f"{row_name} t{seed}", run))
        groups.setdefault(row_name.split("-")[0], []).append(f"{row_name} t{seed}")
    if args.until == "train":
        return 0
    groups["vehicle model"] = ["vehicle model"]
    doc = compare(work, rows, work / "eval")
    text = results(doc, groups, choices, pool, records, scores)
    if args.by_scenario:
        docs = {sc: compare(work, rows, scenario_subset(work / "eval", sc), f"report-{sc}")
                for sc in sorted({c[0] for c in CONDITIONS})
                if any((work / "eval" / SIM_VEHICLE).glob(f"{sc}-s*"))}  # fmt: skip
        text += "\nThe same models on each scenario's held-out drives (one compare each):\n\n"
        text += by_scenario(docs, groups)
    (work / "results.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(main())
