"""``visc eval flow``: score scene-flow models against simulator truth, side by side.

``visc eval flow --model RUN --data DIR [--json]`` scores one model (a run folder, its
``best.json``, or any checkpoint manifest); ``visc eval flow --compare NAME=RUN ... --data DIR``
scores several, with the classical radar baseline (Doppler ego-velocity + rigid flow) computed
in the same run. ``--out DIR`` writes ``eval.json`` and ``eval.md``. ``--figure OUT.png`` (with
``--model``) draws one pair from above, frame 1 warped by the prediction and by the truth
(``--pair K``: the K-th pair of the data folder; default the pair with the most moving points).
``--inference plain|refined`` scores the same weights under another inference setting than the
one their manifest carries (``manifest``, the default).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from radarflow.model import INFERENCES, RadarFlowNet, inference_name, rebuilt, with_inference
from shared.cli import fail
from trainer.data import find_logs
from trainer.evaluation import (
    BASELINE,
    EvalMetrics,
    EvalPair,
    baseline_predictor,
    eval_pairs,
    evaluate,
    model_predictor,
    render,
    report_dict,
    write_report,
)
from trainer.evaluation.figure import busiest, flow_figure
from trainer.training import load_model


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``flow`` under ``visc eval``."""
    p = subparsers.add_parser("flow", help="score scene-flow models on drives with truth")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--model", type=Path, help="run folder or checkpoint manifest")
    which.add_argument("--compare", nargs="+", metavar="NAME=MODEL", help="models side by side")
    p.add_argument("--data", type=Path, required=True, help="held-out logs with .gt.npz")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-baseline", action="store_true", help="leave out the classical row")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--out", type=Path, help="write eval.json and eval.md here")
    p.add_argument("--figure", type=Path, help="with --model: draw one pair to this PNG")
    p.add_argument("--pair", type=int, help="--figure: pair index (default: most movers)")
    p.add_argument(
        "--inference",
        choices=("manifest", *INFERENCES),
        default="manifest",
        help="score every model under this inference setting (default: its manifest's)",
    )
    p.set_defaults(func=run)


def _models(args: argparse.Namespace) -> list[tuple[str, Path]]:
    if args.model is not None:
        return [("model", args.model)]
    out = []
    for item in args.compare:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise fail(f"eval flow: --compare wants NAME=MODEL, got {item!r}")
        out.append((name, Path(path)))
    return out


def _under(model: RadarFlowNet, inference: str) -> RadarFlowNet:
    """``model`` (the same weights) under ``inference``; itself for ``manifest``."""
    if inference == "manifest":
        return model
    return rebuilt(model, with_inference(model.config, inference)).eval()


def _figure(args: argparse.Namespace, pairs: list[EvalPair]) -> int:
    if args.model is None:
        raise fail("eval flow: --figure needs --model")
    k = busiest(pairs) if args.pair is None else args.pair
    if not 0 <= k < len(pairs):
        raise fail(f"eval flow: --pair {k} is not in 0..{len(pairs) - 1}")
    model, ckpt = load_model(args.model)
    model = _under(model, args.inference)
    prediction = model_predictor(model, args.device)(pairs[k])
    name = str(ckpt.manifest["train_config"]["supervision"])
    print(flow_figure(pairs[k], prediction, args.figure, name))
    return 0


def run(args: argparse.Namespace) -> int:
    """Score the models (and the baseline) on every pair of the data folder."""
    models = _models(args)
    pairs = eval_pairs(find_logs(args.data))
    if args.figure is not None:
        return _figure(args, pairs)
    rows: list[tuple[str, EvalMetrics]] = []
    meta: dict[str, object] = {"data": str(args.data), "models": {}}
    for name, where in models:
        model, ckpt = load_model(where)
        model = _under(model, args.inference)
        meta["models"][name] = {  # type: ignore[index]
            "checkpoint": str(ckpt.path),
            "step": ckpt.step,
            "supervision": ckpt.manifest["train_config"]["supervision"],
            "inference": inference_name(model.config),
        }
        rows.append((name, evaluate(model_predictor(model, args.device), pairs)))
    with_baseline = args.compare is not None and not args.no_baseline
    if with_baseline:
        rows.append((BASELINE, evaluate(baseline_predictor(), pairs)))
    if args.out is not None:
        write_report(args.out, rows, meta)
    if args.json:
        body = rows[0][1].to_dict() if args.model is not None else report_dict(rows, meta)
        print(json.dumps(body, indent=2, sort_keys=True))
    else:
        render(rows, sys.stdout)
    return 0
