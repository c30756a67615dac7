"""``visc eval real``: score models and the classical baseline on real radar pairs.

``visc eval real (--model RUN | --compare NAME=RUN...) --data DIR [--json] [--per-pair]
[--out DIR]``: DIR holds raflow-demo JSON pair files; ``--compare`` scores several models side
by side, with the classical baseline, in one run. Always: RTE/RAE against ``trans``,
``L_self``, and the proxy EPE against the rigid flow of ``trans`` (every point treated as
static). Files with ``gt``/``mask`` also get
EPE, AccS, AccR and static/dynamic mIoU against the truth.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from shared.cli import fail
from shared.files import write_text_atomic
from trainer.evaluation import BASELINE
from trainer.evaluation.report import Column, render_table
from trainer.realradar import (
    MOVING_MPS,
    RealEvaluation,
    RealPair,
    RealPredictor,
    label_check,
    motion_subsets,
    read_pairs,
    real_baseline_predictor,
    real_model_predictor,
    score_real,
)
from trainer.training import load_model

COLUMNS: tuple[Column, ...] = (
    ("l_self", "L_self", "{:.4f}"),
    ("rte_m", "RTE m", "{:.3f}"),
    ("rae_deg", "RAE °", "{:.3f}"),
    ("proxy_epe_m", "proxy EPE m", "{:.3f}"),
    ("dynamic_share", "dyn. share", "{:.2f}"),
    ("epe_m", "EPE m", "{:.3f}"),
    ("acc_s", "AccS", "{:.3f}"),
    ("acc_r", "AccR", "{:.3f}"),
    ("miou", "mIoU", "{:.3f}"),
    ("pairs", "pairs", "{}"),
)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``real`` under ``visc eval``."""
    p = subparsers.add_parser("real", help="score a model on real radar pairs (raflow-demo)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--model", type=Path, help="run folder or checkpoint manifest")
    which.add_argument("--compare", nargs="+", metavar="NAME=MODEL", help="models side by side")
    p.add_argument("--data", type=Path, required=True, help="folder of pair *.json files")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-baseline", action="store_true", help="leave out the classical row")
    p.add_argument("--per-pair", action="store_true", help="with --json: add per-pair scores")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--out", type=Path, help="write eval_real.json (with per-pair scores) here")
    p.set_defaults(func=run)


def render(rows: list[tuple[str, RealEvaluation]], stream: Any, title: str) -> None:
    """Print the side-by-side table."""
    table = [(name, ev.metrics.to_dict()) for name, ev in rows]
    render_table(table, COLUMNS, stream, title, width=140)


Scored = tuple[RealEvaluation, dict[str, RealEvaluation]]


def _score(predictor: RealPredictor, pairs: list[RealPair]) -> Scored:
    """All pairs, and each non-empty motion subset, from one pass of the predictor."""
    predictions = [predictor(p) for p in pairs]
    subsets = {
        name: score_real([predictions[i] for i in idx], [pairs[i] for i in idx])
        for name, idx in motion_subsets(pairs).items()
        if idx
    }
    return score_real(predictions, pairs), subsets


def _models(args: argparse.Namespace) -> list[tuple[str, Path]]:
    if args.model is not None:
        return [("model", args.model)]
    named = []
    for item in args.compare:
        name, sep, where = item.partition("=")
        if not sep or not name or not where or name == BASELINE:
            raise fail(
                f"eval real: --compare wants NAME=MODEL (NAME not {BASELINE!r}), got {item!r}"
            )
        named.append((name, Path(where)))
    if len({n for n, _ in named}) != len(named):
        raise fail("eval real: --compare names must differ")
    return named


def run(args: argparse.Namespace) -> int:
    """Score the model(s) (and the baseline) on every pair of the folder."""
    named = _models(args)
    pairs = read_pairs(args.data)
    scored, info = [], {}
    for name, where in named:
        model, ckpt = load_model(where)
        scored.append((name, _score(real_model_predictor(model, args.device), pairs)))
        info[name] = {
            "checkpoint": str(ckpt.path),
            "step": ckpt.step,
            "supervision": ckpt.manifest.get("train_config", {}).get("supervision"),
        }
    if not args.no_baseline:
        scored.append((BASELINE, _score(real_baseline_predictor(), pairs)))
    rows = [(name, ev) for name, (ev, _) in scored]
    meta = {
        "data": str(args.data),
        **({"model": info["model"]} if args.model is not None else {"models": info}),
        "label_check": label_check(pairs),
        "proxy": "proxy_* compare with inv(trans) p - p, every point treated as static",
        "subsets": f"moving: |t(trans)| / interval >= {MOVING_MPS} m/s; still: the rest",
        "order": [name for name, _ in rows],
    }

    def body(per_pair: bool) -> dict[str, Any]:
        methods = {}
        for name, (ev, subsets) in scored:
            entry: dict[str, Any] = ev.to_dict() if per_pair else dict(ev.metrics.to_dict())
            entry["subsets"] = {k: sub.metrics.to_dict() for k, sub in subsets.items()}
            methods[name] = entry
        return {**meta, "methods": methods}

    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(body(True), indent=2, sort_keys=True) + "\n"
        write_text_atomic(args.out / "eval_real.json", text)
    if args.json:
        print(json.dumps(body(args.per_pair), indent=2, sort_keys=True))
    else:
        truth = rows[0][1].metrics.truth_pairs
        title = (
            f"Real radar pairs: {args.data} ({len(pairs)} pairs, {truth} with truth; "
            f"proxy EPE treats every point as static; moving: trans >= {MOVING_MPS} m/s)"
        )
        table = [
            (f"{name} · {k}" if k else name, e)
            for name, (ev, subsets) in scored
            for k, e in [("", ev), *subsets.items()]
        ]
        render(table, sys.stdout, title)
    return 0
