"""``visc train fleet``: retrain on the fleet's stored logs and label shards, on a schedule.

``visc train fleet --model NAME --key KEY [--every S] [--round-id ID] [--from-scratch]
[--eval-data DIR] [--work-dir DIR] [--expires-in S] [--json]`` selects every stored log with
label shards of ``trainer.fleet.labeler_version`` from the catalog, keeps the held-out split
(by log id hash, recorded in the catalog) for validation only, reads logs and shards from the
configured store through a bounded local cache (``DIR/cache``), trains from the promoted model
(or from scratch), scores the candidate and the promoted model on the held-out logs, and gates
and publishes as ``visc model publish`` does (signed with ``KEY``). ``--eval-data`` adds the
harness's figures on drives with truth to the recorded metrics (not to this gate). It skips
the round, with a logged reason, when the fleet is too small or too little new data arrived.
With ``--every S`` it starts a round every ``S`` seconds until SIGINT or SIGTERM. Training
progress goes to stderr; stdout has one result per round (a line, or a JSON document with
``--json``). Settings: ``[trainer.fleet]``
(docs/training.md, "Fleet rounds"). Several GPUs: ``torchrun --nproc-per-node N -m visc train
fleet ...``.

Exit codes (one round): 0 promoted, already published, or skipped (a skip is a normal outcome
of a schedule; ``--json`` and the ``fleet_round_skipped`` event say why), 7 rejected by the
gate, 6 the promoted model was not published by a fleet round (no ``fleet_index`` to compare),
and the usual codes for bad arguments or settings (2), bad input (3), an unreachable backend (5).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shared.cli import fail, settings_from_args
from shared.errors import GateError
from shared.observability import configure_logging, event
from shared.signals import stop_signals
from trainer.commands.schedule import run_on_schedule

if TYPE_CHECKING:
    from trainer.fleet import FleetResult

logger = logging.getLogger("visc.train.fleet")

EXIT_CODES = {"promoted": 0, "unchanged": 0, "skipped": 0, "rejected": GateError.exit_code}


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``fleet`` under ``visc train``."""
    p = subparsers.add_parser("fleet", help="retrain on the fleet's stored data (scheduled)")
    p.add_argument("--model", required=True, help="model name, e.g. radar-flow")
    p.add_argument("--key", type=Path, required=True, help="model signing key (visc model keygen)")
    p.add_argument("--every", type=float, metavar="S", help="start a round every S seconds")
    p.add_argument("--round-id", metavar="ID", help="the round's id (one round only)")
    p.add_argument(
        "--from-scratch", action="store_true",
        help="train from a fresh model (default: trainer.fleet.start, the promoted model)",
    )  # fmt: skip
    p.add_argument(
        "--eval-data", type=Path, metavar="DIR",
        help=(
            "drives with truth: their figures (epe_m, ...) are recorded beside the fleet's, for "
            "a later visc train round's gate; the fleet gate does not read them"
        ),
    )  # fmt: skip
    p.add_argument("--work-dir", type=Path, help="cache and round folders (DATA_DIR/fleet)")
    p.add_argument("--expires-in", type=float, metavar="S", help="release record lifetime")
    p.add_argument("--json", action="store_true", help="print each round's result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run one round, or rounds on a schedule until a stop signal."""
    from shared.catalog import open_catalog
    from shared.protocol import load_private_key
    from shared.store import open_store
    from trainer.fleet import FleetRunner
    from trainer.publishing import evaluate_run
    from trainer.settings import TrainerSettings

    if args.every is not None and not args.every > 0:
        raise fail(f"train fleet: --every {args.every} must be a positive number of seconds")
    if args.round_id is not None and args.every is not None:
        raise fail("train fleet: --round-id names one round; it cannot go with --every")
    settings = settings_from_args(args, TrainerSettings)
    fleet = settings.trainer.fleet
    if args.from_scratch:
        fleet = fleet.model_copy(update={"start": "scratch"})
    private_key = load_private_key(args.key)
    eval_data: Path | None = args.eval_data
    configure_logging(settings.log_level, settings.log_format)
    stop = threading.Event()

    def progress(name: str, fields: Mapping[str, Any]) -> None:
        event(logger, name, **fields)

    with stop_signals(stop, ignore_repeats=False), contextlib.ExitStack() as stack:
        store = stack.enter_context(open_store(settings.store))
        catalog = stack.enter_context(contextlib.closing(open_catalog(settings.catalog)))
        runner = FleetRunner(
            catalog, store, model=args.model, private_key=private_key, settings=fleet,
            work_dir=args.work_dir or settings.data_dir.expanduser() / "fleet",
            ttl_s=args.expires_in, progress=progress, stream=sys.stderr,
            extra_metrics=None if eval_data is None else (lambda run: evaluate_run(run, eval_data)),
        )  # fmt: skip
        return run_on_schedule(
            lambda round_id: _report(runner.run(round_id), args.json),
            args.round_id,
            args.every,
            stop,
            logger,
            "fleet",
        )


def _report(result: FleetResult, as_json: bool) -> int:
    import torch.distributed as dist

    if dist.is_initialized() and dist.get_rank() != 0:  # under torchrun, rank 0 reports
        return EXIT_CODES.get(result.outcome, 1)
    if as_json:
        doc = {"round": result.round_id, "outcome": result.outcome,
               "message": result.message, "summary": dict(result.summary)}  # fmt: skip
        print(json.dumps(doc, indent=1, default=str), flush=True)
    else:
        print(result.message, flush=True)
    return EXIT_CODES.get(result.outcome, 1)
