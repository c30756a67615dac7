"""Regenerate the scene-flow tables of BENCHMARKS.md (paper Tables I and II), resumably.

``python bench/flow_tables.py --work DIR [--conditions clear smoke0.5 ...] [--steps N] [--quick]``

1. simulates urban-car drives with fixed seeds for every condition (training seeds and
   disjoint evaluation seeds, recorded with that condition's smoke),
2. labels every training drive with ``visc label`` (VISC shards beside the logs; the ``depth``
   supervision takes its VIO transforms from them too),
3. trains with ``visc train flow``: ``self`` and ``oracle`` once, on the clear drives (the radar
   barely sees smoke, and neither reads the camera or the depth sensor); ``depth`` and ``visc``
   per condition, on the drives recorded in that smoke (their supervision degrades with it),
4. runs one ``visc eval flow --compare ...`` per condition on its evaluation drives,
5. writes the Markdown tables to ``DIR/tables.md``.

Each step is skipped when its output exists (a run whose ``last.json`` reached the steps asked
for; a partial run resumes). Heavy steps run one at a time with ``nice -n 5`` and one thread.
``--quick`` is a minutes-long smoke test of the whole chain (short drives, few steps).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

VISC = str(Path(sys.executable).with_name("visc"))
VEHICLE = "sim-car-000"
SMOKE = {"clear": 0.0, "smoke0.3": 0.3, "smoke0.5": 0.5, "smoke0.7": 0.7}
SHARED = ("self", "oracle")  # trained once on the clear drives
PER_CONDITION = ("depth", "visc")
LABELS = {
    "self": "self (RaFlow L_self)",
    "depth": "depth (CMFlow-style: depth sensor + VIO)",
    "oracle": "oracle (simulator truth)",
    "visc": "VISC (label shards)",
}


@dataclass(frozen=True)
class Plan:
    """Drive seeds, drive length and training length of one table run."""

    train_seeds: tuple[int, ...]
    eval_seeds: tuple[int, ...]
    seconds: float
    steps: int
    val_every: int
    batch_size: int


FULL = Plan(tuple(range(101, 107)), (201, 202, 203), 12.0, 400, 50, 8)
QUICK = Plan((101, 102, 103), (201,), 3.0, 6, 3, 4)


def say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)


def heavy(cmd: list[str], log: Path | None = None) -> None:
    """Run ``cmd`` niced on one thread; its output to ``log`` (or ours)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    full = ["nice", "-n", "5", *cmd]
    say(" ".join(cmd))
    if log is None:
        subprocess.run(full, env=env, check=True, stdout=subprocess.DEVNULL)
        return
    with log.open("a") as out:
        subprocess.run(full, env=env, check=True, stdout=out, stderr=subprocess.STDOUT)


def drive(work: Path, condition: str, split: str, seed: int, plan: Plan) -> Path:
    """Simulate one drive unless it exists; its MCAP path."""
    folder = work / condition / split / VEHICLE
    mcap = folder / f"urban-car-s{seed}-000.mcap"
    if mcap.is_file():
        return mcap
    tmp = work / condition / f".{split}-{seed}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    heavy(
        [VISC, "sim", "--scenario", "urban-car", "--seconds", str(plan.seconds), "--seed",
         str(seed), "--smoke", str(SMOKE[condition]), "--out", str(tmp)]
    )  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    # Benchmark scratch, no fsync: a drive a power cut tears is simulated again after deleting it.
    for f in (tmp / VEHICLE).iterdir():
        f.rename(folder / f.name)  # the MCAP last: its presence marks the drive as done
    shutil.rmtree(tmp)
    return mcap


def label(mcap: Path) -> None:
    """``visc label`` one training drive unless its shard exists."""
    shard = mcap.with_name(mcap.name.removesuffix(".mcap") + ".labels.npz")
    if shard.is_file():
        return
    tmp = shard.with_name(".tmp." + shard.name)
    heavy([VISC, "label", str(mcap), "--out", str(tmp), "--json"])
    tmp.rename(shard)  # `visc label` wrote it durably; the rename only marks it done (scratch)


def trained(run: Path, steps: int) -> bool:
    last = run / "last.json"
    return last.is_file() and int(json.loads(last.read_text())["step"]) >= steps


def train(work: Path, condition: str, method: str, plan: Plan) -> Path:
    """Train (or resume, or skip) one model; its run folder."""
    run = work / "runs" / condition / method
    if trained(run, plan.steps):
        return run
    run.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        VISC, "train", "flow", "--data", str(work / condition / "train"), "--supervision",
        method, "--out", str(run), "--steps", str(plan.steps), "--val-every",
        str(plan.val_every), "--batch-size", str(plan.batch_size), "--seed", "0", "--device",
        "cpu", "--log-every", "25",
    ]  # fmt: skip
    if (run / "last.json").is_file():
        cmd.append("--resume")
    heavy(cmd, run.with_suffix(".log"))
    return run


def evaluate(work: Path, condition: str, runs: dict[str, Path]) -> Path:
    """One side-by-side ``visc eval flow --compare`` on the condition's evaluation drives."""
    report = work / "reports" / condition
    js = report / "eval.json"
    newest = max((r / "best.json").stat().st_mtime for r in runs.values())
    if js.is_file() and js.stat().st_mtime > newest:
        return js
    compare = [f"{LABELS[m]}={r}" for m, r in runs.items()]
    report.parent.mkdir(parents=True, exist_ok=True)
    heavy(
        [VISC, "eval", "flow", "--compare", *compare, "--data", str(work / condition / "eval"),
         "--out", str(report)],
        work / "reports" / f"{condition}.log",
    )  # fmt: skip
    return js


def table(js: Path, condition: str, plan: Plan, seconds: float) -> str:
    """One condition's Markdown table with its caption."""
    report = json.loads(js.read_text())
    cols = [
        ("epe_m", "EPE m"), ("epe_static_m", "EPE static"), ("epe_dynamic_m", "EPE dyn"),
        ("acc_s", "AccS"), ("acc_r", "AccR"), ("rte_m", "RTE m"), ("rae_deg", "RAE °"),
        ("miou", "mIoU"),
    ]  # fmt: skip
    lines = [
        f"#### {condition} (smoke {SMOKE[condition]})",
        "",
        "| method | " + " | ".join(h for _, h in cols) + " |",
        "| --- | " + " | ".join("---:" for _ in cols) + " |",
    ]
    for name in report["order"]:
        m = report["methods"][name]
        lines.append(
            f"| {name} | " + " | ".join(f"{m.get(k, float('nan')):.3f}" for k, _ in cols) + " |"
        )
    pairs = next(iter(report["methods"].values()))["pairs"]
    steps = {n: v["step"] for n, v in report.get("models", {}).items()}
    lines += [
        "",
        f"{pairs} evaluation pairs (seeds {', '.join(map(str, plan.eval_seeds))}, smoke "
        f"{SMOKE[condition]}); best-by-validation checkpoint steps: "
        + ", ".join(f"{n.split(' ')[0]} {s}" for n, s in steps.items())
        + (f"; eval {seconds:.0f} s" if seconds > 1 else ""),
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--work", type=Path, required=True, help="drives, runs and reports")
    parser.add_argument("--conditions", nargs="+", choices=list(SMOKE), default=["clear"])
    parser.add_argument("--steps", type=int, help="optimiser steps per model (default 400)")
    parser.add_argument("--quick", action="store_true", help="tiny drives and runs (test)")
    parser.add_argument("--until", choices=["sim", "label", "train", "eval"], default="eval")
    args = parser.parse_args()
    plan = QUICK if args.quick else FULL
    if args.steps:
        plan = Plan(plan.train_seeds, plan.eval_seeds, plan.seconds, args.steps,
                    min(plan.val_every, args.steps), plan.batch_size)  # fmt: skip
    work = args.work
    conditions = list(dict.fromkeys(["clear", *args.conditions]))  # shared models need clear
    for c in conditions:
        for seed in plan.train_seeds:
            drive(work, c, "train", seed, plan)
        for seed in plan.eval_seeds:
            drive(work, c, "eval", seed, plan)
    if args.until == "sim":
        return 0
    for c in conditions:
        for seed in plan.train_seeds:
            label(work / c / "train" / VEHICLE / f"urban-car-s{seed}-000.mcap")
    if args.until == "label":
        return 0
    shared = {m: train(work, "clear", m, plan) for m in SHARED}
    sections = []
    for c in args.conditions:
        runs = {"self": shared["self"]}
        runs.update({m: train(work, c, m, plan) for m in PER_CONDITION})
        runs["oracle"] = shared["oracle"]
        runs = {m: runs[m] for m in ("self", "depth", "oracle", "visc")}
        if args.until == "train":
            continue
        t0 = time.perf_counter()
        js = evaluate(work, c, runs)
        sections.append(table(js, c, plan, time.perf_counter() - t0))
        (work / "tables.md").write_text("\n".join(sections))
        say(f"wrote {work / 'tables.md'} ({c})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
