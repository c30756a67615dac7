"""``visc train round``: run federated rounds on the latest promoted model.

``visc train round --model NAME --key KEY (--eval-data DIR | --metrics FILE) [--min-updates N]
[--duration S] [--local-steps N] [--learning-rate LR] [--batch-pairs B] [--min-pairs P]
[--max-delta-norm D] [--max-pairs M] [--outlier-factor K] [--combiner C] [--trim-fraction F]
[--clip-norm X] [--clip-factor Y] [--min-cosine Z] [--momentum-beta B] [--server-lr L]
[--first-server-lr L1] [--max-accr-drop A] [--max-miou-drop U] [--objective O]
[--proximal-mu MU] [--every S]`` (the
flags from ``--outlier-factor`` on override the ``[trainer.round]`` settings,
:mod:`trainer.federated.settings`) opens a round (the spec signed with the
model signing ``KEY``, so vehicles verify it with the ``KEY.pub`` they trust for releases),
serves it until ``N`` vehicles have sent updates or ``S`` seconds have passed, aggregates the
updates (bad ones refused; with 3 or more, updates whose delta norm is over ``K`` times the
median or whose direction is against the median's are left out; long deltas clipped; combiner
``mean`` weights each vehicle by at most ``M`` pairs), takes the server-momentum step, and sends
the candidate through evaluate → gate → publish (as ``visc model publish``; the gate also
guards AccR and mIoU). With ``--every S`` it starts a round every ``S`` seconds until SIGINT or
SIGTERM (a stop abandons the open round).

Exit codes (one round): 0 promoted or already published, 7 rejected by the gate, 4 abandoned
(too few updates by the deadline) or no promoted model to start from, 6 another round of the
model still running, and the usual codes for bad arguments (2), bad input (3), an unreachable
backend (5).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from shared.catalog import open_catalog
from shared.cli import fail, settings_from_args
from shared.errors import GateError, NotFoundError
from shared.observability import configure_logging, event
from shared.protocol import load_private_key
from shared.signals import stop_signals
from shared.store import open_store
from shared.transport.session import open_session
from trainer.commands.schedule import run_on_schedule

if TYPE_CHECKING:
    from trainer.federated import RoundResult
    from trainer.publishing import GateRule

logger = logging.getLogger("visc.train.round")

EXIT_CODES = {"promoted": 0, "unchanged": 0, "rejected": GateError.exit_code,
              "abandoned": NotFoundError.exit_code, "failed": 1}  # fmt: skip


#: trainer.federated.rounds.ROUND_GATE's ``max_regression`` and trainer.federated's combiners
#: (literals so that `visc` starts without numpy; a test keeps them equal).
ROUND_MAX_REGRESSION: Final = -0.01
COMBINERS: Final = ("mean", "trimmed_mean", "median")
#: The flags that override a field of the ``[trainer.round]`` settings (default None: the
#: setting's).
FED_ROUND: Final = "default: [trainer.round] setting, VISC_TRAINER__ROUND__{}"
#: shared.federated.OBJECTIVES (a literal so that `visc` starts without numpy; a test keeps them
#: equal).
OBJECTIVES: Final = ("self", "visc")


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``round`` under ``visc train``."""
    p = subparsers.add_parser("round", help="run federated rounds (FedAvg of vehicle updates)")
    p.add_argument("--model", required=True, help="model name, e.g. radar-flow")
    p.add_argument("--key", type=Path, required=True, help="model signing key (visc model keygen)")
    scores = p.add_mutually_exclusive_group(required=True)
    scores.add_argument("--eval-data", type=Path, help="held-out drives with truth to score on")
    scores.add_argument("--metrics", type=Path, help="JSON object of figures (tests, dry runs)")
    p.add_argument("--min-updates", type=int, default=2, help="updates needed to aggregate")
    p.add_argument("--duration", type=float, default=600.0, metavar="S", help="round length")
    # RoundRules' defaults as literals (importing it would pull numpy into every visc start);
    # a test keeps them equal
    p.add_argument("--local-steps", type=int, default=100, help="training steps per vehicle")
    p.add_argument("--learning-rate", type=float, default=1e-3, help="vehicles' Adam rate")
    p.add_argument("--batch-pairs", type=int, default=8, help="radar frame pairs per step")
    p.add_argument("--min-pairs", type=int, default=16, help="pairs a vehicle must train on")
    p.add_argument(
        "--max-delta-norm", type=float, default=10.0, help="largest L2 distance from the base"
    )
    p.add_argument(
        # shared.federated.DEFAULT_MAX_PAIRS, not imported here (it would pull numpy into
        # every visc start); a test checks that the two agree
        "--max-pairs", type=int, default=256,
        help="most pairs a vehicle trains on and is weighted by (the edge's default too)",
    )  # fmt: skip
    p.add_argument(
        "--outlier-factor", type=float, metavar="K",
        help=(
            "leave out updates whose delta norm is over K x the median (3+ updates; 0 = off; "
            + FED_ROUND.format("OUTLIER_FACTOR") + ", 3)"
        ),
    )  # fmt: skip
    agg = p.add_argument_group(
        "aggregation and gate guards (docs/federated.md, 'Robust aggregation'); each flag "
        "overrides the [trainer.round] setting of its name (VISC_TRAINER__ROUND__NAME)"
    )
    for flag, kind, metavar, text in (
        ("--combiner", str, None,
         "mean: FedAvg, pair-weighted; trimmed_mean / median: coordinate-wise, equal weights "
         "(mean)"),
        ("--trim-fraction", float, "F",
         "trimmed_mean drops floor(F x n) values at each end of every coordinate (0.25)"),
        ("--clip-norm", float, "X", "scale deltas longer than X down to X (0 = off; 0)"),
        ("--clip-factor", float, "Y",
         "scale deltas longer than Y x the median delta norm down to it (0 = off, or >= 1; 0)"),
        ("--min-cosine", float, "Z",
         "leave out updates whose cosine with the coordinate-wise median delta is below Z "
         "(3+ updates; -1 = off; 0)"),
        ("--momentum-beta", float, "B",
         "server momentum (FedAvgM) m = B m_prev + delta (0 = off; 0)"),
        ("--server-lr", float, "L",
         "server learning rate on a base that is a round's aggregate: new = base + L m (1)"),
        ("--first-server-lr", float, "L1",
         "server learning rate on any other base, e.g. the first round after central training "
         "(1)"),
        ("--max-accr-drop", float, "A",
         "the gate refuses a candidate whose acc_r falls by more than A (negative: off; 0.01)"),
        ("--max-miou-drop", float, "U",
         "the gate refuses a candidate whose miou falls by more than U (negative: off; 0.01)"),
        ("--objective", str, None,
         "what the vehicles train with: self (radar-only L_self on their radar pairs) or visc "
         "(the full VISC objective on the label shards they made themselves; needs "
         "edge.labelling.enabled on the vehicles) (self)"),
        ("--proximal-mu", float, "MU",
         "FedProx: each local step adds MU/2 ||w - w_base||^2 (0 = off; 0)"),
    ):  # fmt: skip
        choices = {"--combiner": COMBINERS, "--objective": OBJECTIVES}.get(flag)
        agg.add_argument(flag, type=kind, metavar=metavar, help=text, choices=choices)
    p.add_argument("--every", type=float, metavar="S", help="start a round every S seconds")
    p.add_argument(
        "--round-id", metavar="ID",
        help=(
            "the round's id (one round only; default: a new time-stamped id). The id seeds each "
            "vehicle's local training, so a fixed id makes a round reproducible"
        ),
    )  # fmt: skip
    p.add_argument("--gate-metric", default="epe_m", help="metric the gate compares")
    p.add_argument(
        "--max-regression", type=float, default=ROUND_MAX_REGRESSION,
        help=(
            "allowed relative worsening of the gate metric against the promoted model; negative: "
            "a required improvement (default %(default)g: a round must improve it by 1 %%, since "
            "a radar-only round's changes under about 0.3 %% are noise; BENCHMARKS.md, "
            "'Federated rounds: effect on held-out accuracy')"
        ),
    )  # fmt: skip
    p.add_argument("--expires-in", type=float, metavar="S", help="release record lifetime")
    p.add_argument("--connect", action="append", metavar="ENDPOINT", help="router endpoint")
    p.add_argument("--work-dir", type=Path, help="candidate checkpoints (default DATA_DIR/fed)")
    p.add_argument("--json", action="store_true", help="print each round's result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run one round, or rounds on a schedule until a stop signal."""
    from trainer.federated import RoundRules, RoundRunner
    from trainer.federated.settings import with_flags
    from trainer.publishing import evaluate_run, read_metrics
    from trainer.settings import TrainerSettings

    settings = settings_from_args(args, TrainerSettings)
    fed = with_flags(settings.trainer.round, vars(args))
    if args.connect:
        settings.zenoh.mode = "client"
        settings.zenoh.connect = list(args.connect)
    if args.every is not None and not args.every > 0:
        raise fail(f"train round: --every {args.every} must be a positive number of seconds")
    if args.round_id is not None and args.every is not None:
        raise fail("train round: --round-id names one round; it cannot go with --every")
    rules = RoundRules(
        min_updates=args.min_updates, duration_s=args.duration, local_steps=args.local_steps,
        learning_rate=args.learning_rate, batch_pairs=args.batch_pairs,
        min_pairs=args.min_pairs, max_delta_norm=args.max_delta_norm, max_pairs=args.max_pairs,
        outlier_factor=fed.outlier_factor, combiner=fed.combiner, trim_fraction=fed.trim_fraction,
        clip_norm=fed.clip_norm, clip_factor=fed.clip_factor, min_cosine=fed.min_cosine,
        momentum_beta=fed.momentum_beta, server_lr=fed.server_lr,
        first_server_lr=fed.first_server_lr, objective=fed.objective, proximal_mu=fed.proximal_mu,
    )  # fmt: skip

    private_key = load_private_key(args.key)
    if args.eval_data is not None:
        eval_data = args.eval_data

        def evaluate(run: Path) -> Mapping[str, Any]:
            return evaluate_run(run, eval_data)

        eval_name = args.eval_data.name
    else:
        fixed = read_metrics(args.metrics)  # read once: a bad file fails before any round

        def evaluate(run: Path) -> Mapping[str, Any]:
            return fixed

        eval_name = str(fixed.get("data", args.metrics.name))
    configure_logging(settings.log_level, settings.log_format)
    stop = threading.Event()

    def progress(name: str, fields: Mapping[str, Any]) -> None:
        event(logger, name, **fields)

    with stop_signals(stop, ignore_repeats=False), contextlib.ExitStack() as stack:
        store = stack.enter_context(open_store(settings.store))
        catalog = stack.enter_context(contextlib.closing(open_catalog(settings.catalog)))
        session = stack.enter_context(open_session(settings.zenoh))
        runner = RoundRunner(
            session, store, catalog, model=args.model, private_key=private_key, rules=rules,
            evaluate=evaluate, work_dir=args.work_dir or settings.data_dir.expanduser() / "fed",
            gate=round_gate(args.gate_metric, args.max_regression, fed.max_accr_drop,
                            fed.max_miou_drop),
            eval_data=eval_name,
            ttl_s=args.expires_in, stop=stop, progress=progress,
        )  # fmt: skip
        return run_on_schedule(
            lambda round_id: _report(runner.run(round_id), args.json),
            args.round_id,
            args.every,
            stop,
            logger,
            "fed",
        )


def round_gate(
    metric: str, max_regression: float, max_accr_drop: float, max_miou_drop: float
) -> GateRule:
    """The gate of the command's rounds: ``metric`` by ``max_regression``, with acc_r and miou
    guarded by the two drops (a negative one: that guard off)."""
    from trainer.publishing import GateRule, MetricGuard

    guards = tuple(
        MetricGuard(name, drop)
        for name, drop in (("acc_r", max_accr_drop), ("miou", max_miou_drop))
        if drop >= 0
    )
    return GateRule(metric, max_regression, guards)


def _report(result: RoundResult, as_json: bool) -> int:
    if as_json:
        doc = {"round": result.spec.round_id, "outcome": result.outcome,
               "message": result.message, "summary": dict(result.summary)}  # fmt: skip
        print(json.dumps(doc, indent=1, default=str))
    else:
        print(result.message)
    return EXIT_CODES.get(result.outcome, 1)
