"""Regenerate the scene-flow tables of BENCHMARKS.md (paper Tables I and II), resumably.

``python bench/flow_tables.py --work DIR [--scenario S] [--conditions clear smoke0.5 ...]
[--steps N | --defaults] [--methods self visc ...] [--jobs 2] [--quick]
[--score-under manifest plain refined]``

1. simulates drives of the scenario (default urban-car) with fixed seeds for every condition
   (training seeds and disjoint evaluation seeds, recorded with that condition's smoke),
2. labels every training drive with ``visc label`` (VISC shards beside the logs; the ``depth``
   supervision takes its VIO transforms from them too) and scores each shard against simulator
   truth with ``visc eval labels``,
3. trains with ``visc train flow``: ``self`` and ``oracle`` once, on the clear drives (the radar
   barely sees smoke, and neither reads the camera or the depth sensor); ``depth`` and ``visc``
   per condition, on the drives recorded in that smoke (their supervision degrades with it),
4. runs one ``visc eval flow --compare ...`` per condition on its evaluation drives,
5. writes the Markdown tables to ``DIR/tables.md``.

``--score-under manifest plain refined`` scores the same trained models once per inference
setting (``visc eval flow --inference``; ``manifest``, the default, as trained: since effd977
``visc train flow`` trains under ``refined`` by default).

``--defaults`` trains as a user does: no ``--steps``, ``--epochs``, ``--val-every`` or
``--batch-size``, so ``visc train flow`` stops early at its own defaults. Every scenario but
urban-car keeps its drives, runs and reports under ``DIR/<scenario>``, so one work folder can hold
several; urban-car's stay where they always were.

Each step is skipped when its output exists (a run whose ``last.json`` reached the steps asked
for, or that early stopping ended; a partial run resumes). Heavy steps run with ``nice -n 5`` and
one thread, one at a time (``--jobs 2``: two trainings at once). ``--quick`` is a minutes-long
smoke test of the whole chain (short drives, few steps).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from trainer.training.config import TrainConfig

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
METHODS = ("self", "depth", "oracle", "visc")  # the tables' row order
SCENARIOS = ("urban-car", "suburban-car", "arterial-car")
INFERENCES = ("manifest", "plain", "refined")  # visc eval flow --inference


@dataclass(frozen=True)
class Plan:
    """Drive seeds, drive length and training length of one table run.

    ``steps`` None trains at ``visc train flow``'s defaults (early stopping; ``val_every`` and
    ``batch_size`` are then not passed either).
    """

    train_seeds: tuple[int, ...]
    eval_seeds: tuple[int, ...]
    seconds: float
    steps: int | None
    val_every: int
    batch_size: int


FULL = Plan(tuple(range(101, 107)), (201, 202, 203), 12.0, 400, 50, 8)
QUICK = Plan((101, 102, 103), (201,), 3.0, 6, 3, 4)


def say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)


def heavy(cmd: list[str], log: Path | None = None) -> float:
    """Run ``cmd`` niced on one thread, its output to ``log`` (or nowhere); its CPU seconds."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    full = ["nice", "-n", "5", *cmd]
    say(" ".join(cmd))
    with open(log, "a") if log is not None else open(os.devnull, "w") as out:
        proc = subprocess.Popen(full, env=env, stdout=out, stderr=out if log else None)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own CPU, whatever runs beside it
        proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise subprocess.CalledProcessError(proc.returncode, full)
    return usage.ru_utime + usage.ru_stime


def scenario_root(work: Path, scenario: str) -> Path:
    """Where one scenario's drives, runs and reports live (urban-car's: ``work`` itself)."""
    return work if scenario == "urban-car" else work / scenario


def drive_path(root: Path, scenario: str, condition: str, split: str, seed: int) -> Path:
    """The MCAP of one drive."""
    return root / condition / split / VEHICLE / f"{scenario}-s{seed}-000.mcap"


def drive(root: Path, scenario: str, condition: str, split: str, seed: int, plan: Plan) -> Path:
    """Simulate one drive unless it exists; its MCAP path."""
    mcap = drive_path(root, scenario, condition, split, seed)
    folder = mcap.parent
    if mcap.is_file():
        return mcap
    tmp = root / condition / f".{split}-{seed}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    heavy(
        [VISC, "sim", "--scenario", scenario, "--seconds", str(plan.seconds), "--seed",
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


def label_quality(mcap: Path) -> dict[str, float]:
    """``visc eval labels`` of one drive's shard against its simulator truth (cached as JSON)."""
    stem = mcap.name.removesuffix(".mcap")
    js = mcap.with_name(stem + ".labels-eval.json")
    if not js.is_file():
        tmp = js.with_name(".tmp." + js.name)
        tmp.unlink(missing_ok=True)
        heavy(
            [VISC, "eval", "labels", str(mcap), "--gt", str(mcap.with_name(stem + ".gt.npz")),
             "--labels", str(mcap.with_name(stem + ".labels.npz")), "--json"],
            tmp,
        )  # fmt: skip
        tmp.rename(js)
    scores: dict[str, float] = json.loads(js.read_text())
    return scores


def trained(run: Path, steps: int | None) -> bool:
    """Whether ``run`` is done: ``steps`` reached, or (None) its early stopping ended it."""
    last = run / "last.json"
    if not last.is_file():
        return False
    manifest = json.loads(last.read_text())
    step = int(manifest["step"])
    if steps is not None:
        return step >= steps
    config = TrainConfig.model_validate(manifest["train_config"])
    if config.drop_steps is not None:  # done once the drop phase's budget is (issue 17)
        drop = manifest.get("lr_drop")
        return drop is not None and step >= int(drop["at_step"]) + config.drop_steps
    stopping = config.early_stopping()
    history = [(int(s), float(v)) for s, v in manifest["history"]]
    return stopping is not None and stopping.reason(history, step) is not None


def train_command(data: Path, method: str, run: Path, plan: Plan) -> list[str]:
    """The ``visc train flow`` command line of one model (``--resume`` not included)."""
    budget = (
        []
        if plan.steps is None
        else ["--steps", str(plan.steps), "--val-every", str(plan.val_every), "--batch-size",
              str(plan.batch_size)]
    )  # fmt: skip
    return [
        VISC, "train", "flow", "--data", str(data), "--supervision", method, "--out", str(run),
        *budget, "--seed", "0", "--device", "cpu", "--log-every", "25",
    ]  # fmt: skip


def train(root: Path, condition: str, method: str, plan: Plan) -> Path:
    """Train (or resume, or skip) one model; its run folder (CPU seconds in ``<run>.cpu.json``)."""
    run = root / "runs" / condition / method
    if trained(run, plan.steps):
        return run
    run.parent.mkdir(parents=True, exist_ok=True)
    cmd = train_command(root / condition / "train", method, run, plan)
    if (run / "last.json").is_file():
        cmd.append("--resume")
    t0, load0 = time.perf_counter(), os.getloadavg()[0]
    cpu_s = heavy(cmd, run.with_suffix(".log"))
    usage = {
        "cpu_s": cpu_s,
        "wall_s": time.perf_counter() - t0,
        "load": [load0, os.getloadavg()[0]],
    }
    with run.with_suffix(".cpu.json").open("a") as f:  # one line per (resumed) piece
        f.write(json.dumps(usage) + "\n")
    return run


def train_all(
    root: Path, jobs: Sequence[tuple[str, str]], plan: Plan, at_once: int
) -> dict[str, Path]:
    """Train every ``(condition, method)`` of ``jobs``, ``at_once`` at a time; run folders by
    ``condition/method``."""
    with ThreadPoolExecutor(max_workers=at_once) as pool:
        done = {f"{c}/{m}": pool.submit(train, root, c, m, plan) for c, m in jobs}
        return {k: f.result() for k, f in done.items()}


def report_dir(work: Path, condition: str, inference: str = "manifest") -> Path:
    """Where one condition's evaluation under ``inference`` goes (``manifest``: as trained, the
    folder it always had)."""
    name = condition if inference == "manifest" else f"{condition}-{inference}"
    return work / "reports" / name


def evaluate(
    work: Path, condition: str, runs: dict[str, Path], inference: str = "manifest"
) -> Path:
    """One side-by-side ``visc eval flow --compare`` on the condition's evaluation drives, every
    model under ``inference`` (``visc eval flow --inference``; ``manifest``: as trained)."""
    report = report_dir(work, condition, inference)
    js = report / "eval.json"
    newest = max((r / "best.json").stat().st_mtime for r in runs.values())
    if js.is_file() and js.stat().st_mtime > newest:
        return js
    compare = [f"{LABELS[m]}={r}" for m, r in runs.items()]
    report.parent.mkdir(parents=True, exist_ok=True)
    heavy(
        [VISC, "eval", "flow", "--compare", *compare, "--data", str(work / condition / "eval"),
         "--out", str(report), "--inference", inference],
        report.with_suffix(".log"),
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
    models = report.get("models", {})
    under = sorted({str(v.get("inference", "?")) for v in models.values()})
    lines = [
        f"#### {condition} (smoke {SMOKE[condition]})"
        + (f", models under {' / '.join(under)} inference" if under else ""),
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
    steps = {n: v["step"] for n, v in models.items()}
    lines += [
        "",
        f"{pairs} evaluation pairs (seeds {', '.join(map(str, plan.eval_seeds))}, smoke "
        f"{SMOKE[condition]}); best-by-validation checkpoint steps: "
        + ", ".join(f"{n.split(' ')[0]} {s}" for n, s in steps.items())
        + (f"; eval {seconds:.0f} s" if seconds > 1 else ""),
        "",
    ]
    return "\n".join(lines)


def training_table(runs: dict[str, Path]) -> str:
    """Steps (best), CPU minutes and pairs per second of each run (from its manifests and the
    ``<run>.cpu.json`` that :func:`train` wrote; a row with no such file shows no cost)."""
    lines = [
        "| model | steps (best) | stopped | CPU min | pairs/CPU-s | pairs/s | load |",
        "| --- | ---: | --- | ---: | ---: | ---: | --- |",
    ]
    for name, run in runs.items():
        last = json.loads((run / "last.json").read_text())
        best = json.loads((run / "best.json").read_text())
        config = TrainConfig.model_validate(last["train_config"])
        pairs = int(last["step"]) * config.batch_size
        usage_file = run.with_suffix(".cpu.json")
        pieces = (
            [json.loads(x) for x in usage_file.read_text().splitlines()]
            if usage_file.is_file()
            else []
        )
        cpu = sum(u["cpu_s"] for u in pieces)
        wall = sum(u["wall_s"] for u in pieces)
        loads = [x for u in pieces for x in u["load"]]
        stopped = "fixed" if config.steps or config.epochs else "early stopping"
        cost = (
            f"{cpu / 60:.1f} | {pairs / cpu:.1f} | {pairs / wall:.1f} | "
            f"{min(loads):.1f}-{max(loads):.1f}"
            if pieces
            else " | | |"
        )
        lines.append(f"| {name} | {last['step']} ({best['step']}) | {stopped} | {cost} |")
    return "\n".join(lines) + "\n"


LABEL_COLS = (
    ("static_epe_m", "static EPE"), ("dynamic_epe_m", "dynamic EPE"),
    ("dynamic_rigid_only_epe_m", "rigid-only on dynamic"), ("mask_precision", "mask precision"),
    ("mask_recall", "mask recall"), ("labelled_share", "labelled share"),
)  # fmt: skip


def labels_table(scores: dict[str, dict[str, float]]) -> str:
    """The pseudo-label quality of each training drive (``visc eval labels``), and the mean."""
    head = "| drive | " + " | ".join(h for _, h in LABEL_COLS) + " |"
    lines = [head, "| --- | " + " | ".join("---:" for _ in LABEL_COLS) + " |"]
    rows = {
        **scores,
        "mean": {k: sum(s[k] for s in scores.values()) / len(scores) for k, _ in LABEL_COLS},
    }
    for name, s in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{s[k]:.4f}" for k, _ in LABEL_COLS) + " |")
    return "\n".join(lines) + "\n"


def plan_of(quick: bool, steps: int | None, defaults: bool) -> Plan:
    """The plan the flags ask for: ``--quick``'s or the full one, with ``--steps`` or at the
    trainer's defaults (``--defaults``)."""
    plan = QUICK if quick else FULL
    if defaults:
        return replace(plan, steps=None)
    if steps:
        return replace(plan, steps=steps, val_every=min(plan.val_every, steps))
    return plan


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--work", type=Path, required=True, help="drives, runs and reports")
    parser.add_argument("--scenario", choices=SCENARIOS, default="urban-car")
    parser.add_argument("--conditions", nargs="+", choices=list(SMOKE), default=["clear"])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--steps", type=int, help="optimiser steps per model (default 400)")
    budget.add_argument(
        "--defaults", action="store_true", help="train at visc train flow's defaults"
    )
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=1, help="trainings at once")
    parser.add_argument("--quick", action="store_true", help="tiny drives and runs (test)")
    parser.add_argument("--until", choices=["sim", "label", "train", "eval"], default="eval")
    parser.add_argument(
        "--score-under",
        nargs="+",
        choices=INFERENCES,
        default=["manifest"],
        help="score the trained models under each inference setting (default: as trained)",
    )
    args = parser.parse_args()
    plan = plan_of(args.quick, args.steps, args.defaults)
    scenario = args.scenario
    root = scenario_root(args.work, scenario)
    methods = [m for m in METHODS if m in args.methods]
    conditions = list(dict.fromkeys(["clear", *args.conditions]))  # shared models need clear
    for c in conditions:
        for seed in plan.train_seeds:
            drive(root, scenario, c, "train", seed, plan)
        for seed in plan.eval_seeds:
            drive(root, scenario, c, "eval", seed, plan)
    if args.until == "sim":
        return 0
    quality: dict[str, dict[str, float]] = {}
    for c in conditions:
        for seed in plan.train_seeds:
            mcap = drive_path(root, scenario, c, "train", seed)
            label(mcap)
            quality[f"{c} s{seed}"] = label_quality(mcap)
    sections = ["#### Pseudo-labels of the training drives", "", labels_table(quality)]
    (root / "tables.md").write_text("\n".join(sections))
    if args.until == "label":
        return 0
    jobs = [("clear", m) for m in SHARED if m in methods]
    jobs += [(c, m) for c in args.conditions for m in PER_CONDITION if m in methods]
    trained_runs = train_all(root, jobs, plan, args.jobs)
    for c in args.conditions:
        runs = {m: trained_runs[f"{'clear' if m in SHARED else c}/{m}"] for m in methods}
        if args.until == "train":
            continue
        for inference in args.score_under:
            t0 = time.perf_counter()
            js = evaluate(root, c, runs, inference)
            sections.append(table(js, c, plan, time.perf_counter() - t0))
        sections += ["Training:", "", training_table({LABELS[m]: r for m, r in runs.items()})]
        (root / "tables.md").write_text("\n".join(sections))
        say(f"wrote {root / 'tables.md'} ({c})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
