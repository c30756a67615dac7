"""Where flow errors come from, by range and motion: pseudo-labels and models against the truth.

``python bench/arterial_breakdown.py --data DIR [--compare NAME=RUN ...] [--bins 0 20 40 70]
[--inference manifest|refined ...] [--summary] [--json]``

For every ``<vehicle>/<log>.mcap`` of ``DIR`` with its ``.gt.npz``: the EPE of the VISC label
shard beside it (``<log>.labels.npz``; the label a VISC run trains on: dynamic flow where the
labeler gave one, else static flow) and of each model (its best checkpoint, every point, as
``visc eval flow`` scores it) against simulator truth, per range bin of the frame-1 point
(metres from the radar) and per truth class (static, moving), with the share of points in each
bin. Meant for validation or training drives (never to choose anything on evaluation drives).

``--inference`` scores each model under each setting named: ``manifest`` (its configuration as
trained) and ``refined`` (:func:`radarflow.model.refined_inference`: the same weights with the
Doppler-refined rigid fit and the checked-radial prior); rows are named ``NAME (setting)`` when
more than one is given. ``--summary`` prints, instead of the bins, the harness's pooled figures
(EPE all/static/moving, RTE, RAE, mIoU: what ``visc eval flow`` reports) per model and setting
beside the classical baseline, with each model's best step.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radarflow.model import RadarFlowNet, rebuilt, refined_inference
from shared.labels import LabelShard, read_shard
from supervision.truth import truth_flows
from trainer.data import find_logs
from trainer.evaluation import (
    BASELINE,
    EvalPair,
    baseline_predictor,
    eval_pairs,
    evaluate,
    model_predictor,
)
from trainer.training import load_model

BINS = (0.0, 20.0, 40.0, 70.0)  # metres; the last bin is open


@dataclass(frozen=True)
class Cell:
    """EPE of one range bin and truth class, with its point count and share of all points."""

    source: str
    bin: str
    motion: str
    epe_m: float
    points: int
    share: float


def bin_names(bins: tuple[float, ...]) -> list[str]:
    """``lo-hi m`` per bin, the last open (``70+ m``)."""
    edges = [*bins, math.inf]
    return [
        f"{lo:g}-{hi:g} m" if hi < math.inf else f"{lo:g}+ m"
        for lo, hi in itertools.pairwise(edges)
    ]


def binned(
    source: str,
    err: NDArray[np.floating],
    rng: NDArray[np.floating],
    moving: NDArray[np.bool_],
    bins: tuple[float, ...] = BINS,
) -> list[Cell]:
    """Mean of ``err`` per range bin and motion class (``all``, ``static``, ``moving``)."""
    which = np.digitize(rng, bins[1:])  # 0 .. len(bins) - 1
    cells = []
    total = max(len(err), 1)
    for b, name in enumerate(bin_names(bins)):
        in_bin = which == b
        for motion, mask in (
            ("all", in_bin),
            ("static", in_bin & ~moving),
            ("moving", in_bin & moving),
        ):
            n = int(mask.sum())
            e = float(err[mask].mean()) if n else math.nan
            cells.append(Cell(source, name, motion, e, n, n / total))
    return cells


def shard_errors(
    shard: LabelShard, truth: Path
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Per point of one shard: the label's EPE against ``truth`` (the label a VISC run trains
    on: dynamic flow where given, else static flow), its range, truly moving."""
    gt = truth_flows(shard, truth)
    a = shard.arrays
    label = np.where(
        a["dynamic_flow_valid"][:, None], np.nan_to_num(a["dynamic_flow"]), a["static_flow"]
    ).astype(np.float64)
    err = np.linalg.norm(label - gt["flow"], axis=1)
    rng = np.linalg.norm(a["pc1"][:, :3].astype(np.float64), axis=1)
    return err, rng, gt["dynamic"]


def label_errors(data: Path) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Per point of every shard under ``data``: label EPE, range, truly moving."""
    errs, rngs, moving = [], [], []
    for files in find_logs(data):
        shard = read_shard(files.labels)
        err, rng, mov = shard_errors(shard, files.mcap.with_name(files.log + ".gt.npz"))
        errs.append(err)
        rngs.append(rng)
        moving.append(mov)
    return np.concatenate(errs), np.concatenate(rngs), np.concatenate(moving)


INFERENCE = ("manifest", "refined")


def model_under(run: Path, inference: str) -> tuple[RadarFlowNet, int]:
    """The best checkpoint of ``run`` under an ``INFERENCE`` setting, and its step."""
    model, ckpt = load_model(run)
    if inference == "refined":
        model = rebuilt(model, refined_inference(model.config))
    return model.eval(), ckpt.step


def model_errors(
    model: RadarFlowNet, pairs: list[EvalPair]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Per point of every pair: the model's EPE, range, truly moving."""
    predict = model_predictor(model)
    errs, rngs, moving = [], [], []
    for pair in pairs:
        if not len(pair.pc1):
            continue
        flow = predict(pair).flow
        errs.append(np.linalg.norm(np.asarray(flow, np.float64) - pair.flow, axis=1))
        rngs.append(np.linalg.norm(pair.pc1[:, :3].astype(np.float64), axis=1))
        moving.append(pair.dynamic)
    return np.concatenate(errs), np.concatenate(rngs), np.concatenate(moving)


def markdown(cells: list[Cell], bins: tuple[float, ...]) -> str:
    """One row per source and motion class, one column per range bin: ``EPE (share %)``."""
    names = bin_names(bins)
    lines = [
        "| source | motion | " + " | ".join(names) + " |",
        "| --- | --- | " + " | ".join("---:" for _ in names) + " |",
    ]
    keyed = {(c.source, c.motion, c.bin): c for c in cells}
    for source in dict.fromkeys(c.source for c in cells):
        for motion in ("all", "static", "moving"):
            row = [keyed[(source, motion, b)] for b in names]
            body = " | ".join(f"{c.epe_m:.3f} ({100 * c.share:.1f} %)" for c in row)
            lines.append(f"| {source} | {motion} | {body} |")
    return "\n".join(lines)


SUMMARY_HEAD = (
    "| source | best step | EPE m | EPE static | EPE dyn | RTE m | RAE deg | mIoU |\n"
    "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
)


def summary_row(name: str, step: int | None, m: dict[str, float | int]) -> str:
    """One ``--summary`` row from :class:`trainer.evaluation.EvalMetrics`'s dict."""
    figures = ("epe_m", "epe_static_m", "epe_dynamic_m", "rte_m", "rae_deg", "miou")
    body = " | ".join(f"{float(m[k]):.4f}" for k in figures)
    return f"| {name} | {'' if step is None else step} | {body} |"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="<vehicle>/<log>.mcap + truth")
    parser.add_argument("--compare", nargs="*", default=[], metavar="NAME=RUN")
    parser.add_argument("--no-labels", action="store_true", help="models only (no shards)")
    parser.add_argument("--bins", type=float, nargs="+", default=list(BINS))
    parser.add_argument("--inference", nargs="+", choices=INFERENCE, default=["manifest"])
    parser.add_argument("--summary", action="store_true", help="pooled figures, no bins")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    bins = tuple(args.bins)
    pairs = eval_pairs(find_logs(args.data))
    models = []
    for spec in args.compare:
        name, _, run = spec.partition("=")
        for setting in args.inference:
            label = name if len(args.inference) == 1 else f"{name} ({setting})"
            models.append((label, *model_under(Path(run), setting)))
    if args.summary:
        rows: dict[str, tuple[int | None, dict[str, float | int]]] = {
            n: (step, evaluate(model_predictor(m), pairs).to_dict()) for n, m, step in models
        }
        rows[BASELINE] = (None, evaluate(baseline_predictor(), pairs).to_dict())
        if args.json:
            print(json.dumps({n: {"best_step": s, **m} for n, (s, m) in rows.items()}, indent=1))
        else:
            print("\n".join([SUMMARY_HEAD, *(summary_row(n, s, m) for n, (s, m) in rows.items())]))
        return 0
    cells: list[Cell] = []
    if not args.no_labels:
        cells += binned("VISC labels", *label_errors(args.data), bins)
    for name, model, _ in models:
        cells += binned(name, *model_errors(model, pairs), bins)
    if args.json:
        print(json.dumps([asdict(c) for c in cells], indent=1))
    else:
        print(markdown(cells, bins))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
