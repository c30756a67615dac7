"""``visc edge``: the vehicle daemon (``run``), its queue (``queue``), its read-only status
(``status``), imports (``upload``), a one-shot model update (``model-update``), the model's
release state (``model-release``), a one-shot federated round answer (``fed-update``) and the
vehicle's own labelling of its logs (``label``, :mod:`edge_agent.commands.label`)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from edge_agent.agent import EdgeAgent
from edge_agent.errors import EdgeConfigError
from edge_agent.ingest_client import vehicle_signer
from edge_agent.installed import MODELS_DIR
from edge_agent.settings import EdgeAgentSettings
from edge_agent.sources import ReplaySource, SensorMessage, SimSource
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState
from edge_agent.status import NO_UPLOAD_LINE, read_queue, status_lines, vehicle_status
from shared.cli import settings_from_args
from shared.errors import InvalidInputError, NotFoundError, UnavailableError
from shared.ids import model_name
from shared.logs import LogError, inspect_log
from shared.observability import configure_logging, event
from shared.retry import RetryPolicy
from shared.signals import StopRequested, stop_signals
from shared.transport.session import open_session

logger = logging.getLogger("visc.edge")


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``visc edge`` and its subcommands."""
    parser = subparsers.add_parser("edge", help="the vehicle daemon and its spool")
    sub = parser.add_subparsers(dest="edge_command", metavar="SUBCOMMAND", required=True)

    run = sub.add_parser(
        "run",
        help="record, spool and upload until SIGTERM",
        description="Run the recorder (with a source), deleter, uploader and telemetry.",
    )
    _common(run)
    source = run.add_mutually_exclusive_group()
    source.add_argument("--replay", nargs="+", type=Path, metavar="MCAP", help="replay these logs")
    source.add_argument("--sim", type=float, metavar="SECONDS", help="simulate a drive this long")
    source.add_argument(
        "--rosbag2", type=Path, metavar="DIR",
        help="adopt each closed split `ros2 bag record -s mcap` writes under DIR",
    )  # fmt: skip
    source.add_argument(
        "--ros2-zenoh", action="store_true",
        help="record the ROS 2 topics rmw_zenoh publishes (edge.ros2_topics)",
    )  # fmt: skip
    run.add_argument("--sim-seed", type=int, default=0)
    run.add_argument("--keep-time", action="store_true", help="replay with the logs' own stamps")
    run.add_argument("--fast", action="store_true", help="replay as fast as possible")
    run.add_argument("--private-key", type=Path, help="ed25519 key (edge.private_key)")
    _ingest_key(run)
    run.add_argument("--connect", action="append", metavar="ENDPOINT", help="router endpoint")
    _model_options(run)
    run.add_argument(
        "--federated",
        action="store_true",
        help="answer the model's federated rounds in the background (edge.federated)",
    )
    run.set_defaults(func=run_command)

    update = sub.add_parser(
        "model-update",
        help="fetch, verify and install the latest model once",
        description="Ask for the latest promoted model; verify, install and smoke-test it.",
    )
    _common(update)
    update.add_argument("--connect", action="append", metavar="ENDPOINT", help="router endpoint")
    _model_options(update)
    update.add_argument("--json", action="store_true")
    update.set_defaults(func=model_update_command)

    release = sub.add_parser(
        "model-release",
        help="show the model's accepted release state; --clear a corrupt one",
        description="Print the release record this vehicle accepted last. While that state is "
        "corrupt every release is refused; --clear moves it aside, so the next validly signed "
        "record at or above edge.model_min_release is accepted.",
    )
    _common(release)
    release.add_argument("--model", metavar="NAME", help="the model (edge.model_name)")
    release.add_argument("--clear", action="store_true", help="move a corrupt state aside")
    release.add_argument("--json", action="store_true")
    release.set_defaults(func=model_release_command)

    fed = sub.add_parser(
        "fed-update",
        help="answer the open federated round once",
        description="Ask for the model's open federated round; if it is ours to answer, "
        "fine-tune the installed model on the spool's radar frames and send the weights.",
    )
    _common(fed)
    fed.add_argument("--connect", action="append", metavar="ENDPOINT", help="router endpoint")
    fed.add_argument("--private-key", type=Path, help="ed25519 key (edge.private_key)")
    _ingest_key(fed)
    _model_options(fed)
    fed.add_argument("--json", action="store_true")
    fed.set_defaults(func=fed_update_command)

    queue = sub.add_parser("queue", help="show the spool: each log, its state and progress")
    _common(queue)
    queue.add_argument("--json", action="store_true", help="one JSON document")
    queue.set_defaults(func=queue_command)

    status = sub.add_parser(
        "status",
        help="show the vehicle's state: queue, installed models, round answers (read-only)",
        description="Print the spool's queue by upload state, each installed model (the "
        "version it runs, the accepted release, every installed version) and the federated "
        "round answers, newest first. Reads only; safe while `visc edge run` runs.",
    )
    _common(status)
    status.add_argument("--model", metavar="NAME", help="only this model (default: every one)")
    status.add_argument("--json", action="store_true", help="one JSON document (with schema)")
    status.set_defaults(func=status_command)

    upload = sub.add_parser(
        "upload",
        help="add existing MCAP files to the spool for upload (kept, never sent, with "
        "edge.uploads = false)",
    )
    _common(upload)
    upload.add_argument("files", nargs="+", type=Path, metavar="FILE")
    upload.add_argument("--priority", type=int, default=0, help="higher goes first")
    upload.add_argument("--pin", action="store_true", help="upload before everything else")
    upload.add_argument("--json", action="store_true")
    upload.set_defaults(func=upload_command)

    requeue = sub.add_parser(
        "requeue", help="change logs' priority or pin; a rejected log is queued again"
    )
    _common(requeue)
    requeue.add_argument("logs", nargs="+", metavar="LOG")
    requeue.add_argument("--priority", type=int, help="higher goes first")
    requeue.add_argument("--pin", action=argparse.BooleanOptionalAction, help="(un)pin")
    requeue.add_argument("--json", action="store_true")
    requeue.set_defaults(func=requeue_command)

    from edge_agent.commands.label import add_label_command  # it uses this module's options

    add_label_command(sub)


def _model_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", metavar="NAME", help="model to fetch and run (edge.model_name)")
    parser.add_argument(
        "--model-key", action="append", metavar="KEY", help="trusted signing key (edge.model_keys)"
    )


def _ingest_key(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--ingest-key", action="append", metavar="KEY",
        help="trusted ingest reply key, KEY.pub or 64 hex digits (edge.ingest_keys)",
    )  # fmt: skip


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicle", help="vehicle id (edge.vehicle)")
    parser.add_argument("--spool", type=Path, help="spool folder (edge.spool_dir)")


def _settings(args: argparse.Namespace) -> EdgeAgentSettings:
    settings = settings_from_args(args, EdgeAgentSettings)
    if args.vehicle:
        settings.edge.vehicle = args.vehicle
    if args.spool:
        settings.edge.spool_dir = args.spool
    if getattr(args, "private_key", None):
        settings.edge.private_key = args.private_key
    if getattr(args, "connect", None):
        settings.zenoh.mode = "client"
        settings.zenoh.connect = list(args.connect)
    if getattr(args, "model", None):
        settings.edge.model_name = model_name(args.model)
    if getattr(args, "model_key", None):
        settings.edge.model_keys = list(args.model_key)
    if getattr(args, "ingest_key", None):
        settings.edge.ingest_keys = list(args.ingest_key)
    if getattr(args, "federated", False):
        settings.edge.federated = True
    return settings


def _spool(settings: EdgeAgentSettings) -> Spool:
    return Spool(settings.spool_dir, settings.edge.vehicle, settings.edge.chunk_size)


def run_command(args: argparse.Namespace) -> int:
    """Run the edge agent until SIGINT or SIGTERM."""
    settings = _settings(args)
    edge = settings.edge
    signer = vehicle_signer(edge)  # its key, and the ingest keys whose replies it trusts
    configure_logging(settings.log_level, settings.log_format)
    stop = threading.Event()
    source: Iterable[SensorMessage] | None = None
    if args.replay:
        source = ReplaySource(
            args.replay,
            edge.topics,
            retime=not args.keep_time,
            realtime=not args.fast,
            sleep=stop.wait,  # pacing ends at once on a stop
            stop=stop,
        )
    elif args.sim is not None:
        fields = {"seconds": args.sim, "seed": args.sim_seed}
        source = SimSource(fields, realtime=not args.fast, sleep=stop.wait, stop=stop)
    elif args.rosbag2 is not None or args.ros2_zenoh:
        from edge_agent import ros2_capture

        if args.rosbag2 is not None:
            source = ros2_capture.rosbag2_source(settings, args.rosbag2, stop)
        else:
            source = ros2_capture.ros2_zenoh_source(settings, stop)
    # A vehicle may boot before its network or router is up: it records at once, and the
    # agent keeps opening the session (with the retry policy's backoff) for the uploader.
    agent = EdgeAgent(
        edge,
        settings.spool_dir,
        None,
        signer,
        source,
        connect=lambda: open_session(settings.zenoh),
        retry=RetryPolicy.from_settings(settings.retry),
        stop=stop,
    )
    try:
        with stop_signals():
            agent.run()  # its finally stops every daemon when StopRequested unwinds it
    except StopRequested as caught:
        event(logger, "edge_signal", signal=caught.signal_name)
    return 0


def queue_row(state: SpoolLogState) -> dict[str, Any]:
    """One log of the queue as a JSON-ready row."""
    return {
        "log": state.log,
        "state": state.state,
        "size": state.size,
        "chunks": state.n_chunks,
        "acked": state.acked_chunks,
        "progress": round(state.acked_chunks / state.n_chunks, 4),
        "priority": state.priority,
        "pinned": state.pinned,
        "source": state.source,
        "sha256": state.sha256,
        "object_key": state.object_key,
        "reasons": list(state.reasons),
    }


def queue_command(args: argparse.Namespace) -> int:
    """Print the spool's logs (upload order first), usage and the files set aside."""
    from edge_agent.uploader import ORDER_KEYS

    settings = _settings(args)
    spool = _spool(settings)
    queue = read_queue(spool)
    order = ORDER_KEYS[settings.edge.upload_order]  # the order the uploader sends them in
    states = sorted(queue.logs, key=lambda s: (not s.pending, *order(s)))
    doc: dict[str, Any] = {
        "vehicle": spool.vehicle,
        "spool": str(spool.root),
        "usage_bytes": queue.usage_bytes,
        "quota_bytes": settings.edge.quota_bytes,
        "logs": [queue_row(s) for s in states],
        "recording": list(queue.recording),
        "broken": list(queue.broken),
        "problems": [{"log": log, "error": why} for log, why in queue.problems],
        "uploads": settings.edge.uploads,
    }
    if args.json:
        print(json.dumps(doc, indent=1))
        return 0
    print(f"spool {doc['spool']}: {doc['usage_bytes']} of {doc['quota_bytes']} bytes")
    if not settings.edge.uploads:
        print(NO_UPLOAD_LINE)
    print(f"{'log':<44} {'state':<12} {'progress':>13} {'size':>11} prio")
    for row in doc["logs"]:
        progress = f"{row['acked']}/{row['chunks']}"
        pin = " pinned" if row["pinned"] else ""
        print(
            f"{row['log']:<44} {row['state']:<12} {progress:>13} {row['size']:>11} "
            f"{row['priority']:>4}{pin}"
        )
    for name in doc["recording"]:
        print(f"recording: {name}")
    for name in doc["broken"]:
        print(f"set aside: {name}")
    for problem in doc["problems"]:
        print(f"unusable state: {problem['log']}: {problem['error']}")
    return 0


def status_command(args: argparse.Namespace) -> int:
    """Print the vehicle's status (:func:`edge_agent.status.vehicle_status`); exit 4 when the
    spool folder does not exist."""
    settings = _settings(args)
    status = vehicle_status(
        settings.spool_dir, settings.edge.vehicle, args.model, uploads=settings.edge.uploads
    )
    if args.json:
        print(status.to_json())
        return 0
    for line in status_lines(status):
        print(line)
    return 0


def upload_command(args: argparse.Namespace) -> int:
    """Check each file is an MCAP log, then copy it into the spool for upload."""
    settings = _settings(args)
    spool = _spool(settings)
    for path in args.files:  # check them all before adding any
        try:
            inspect_log(path)
        except (LogError, OSError) as err:
            raise InvalidInputError(f"{path}: not a readable MCAP log: {err}") from err
    added = [spool.add_file(p, priority=args.priority, pinned=args.pin) for p in args.files]
    if not settings.edge.uploads:  # spooled for the vehicle's own labelling, never sent
        print(NO_UPLOAD_LINE, file=sys.stderr)
    for path, state in zip(args.files, added, strict=True):
        if args.json:
            print(json.dumps({"file": str(path), **queue_row(state)}))
        else:
            print(f"{path} -> {state.log} ({state.size} bytes, {state.n_chunks} chunks)")
    sys.stdout.flush()
    return 0


def requeue_command(args: argparse.Namespace) -> int:
    """Set priority/pin of each log; a ``rejected`` log goes back to ``recorded``."""
    settings = _settings(args)
    spool = _spool(settings)
    states = [spool.state(log) for log in args.logs]  # every log must exist before any change
    for state in states:
        changes: dict[str, Any] = {}
        if args.priority is not None:
            changes["priority"] = args.priority
        if args.pin is not None:
            changes["pinned"] = args.pin
        if state.state == "rejected":
            changes |= {"state": "recorded", "reasons": ()}
        row = queue_row(spool.update(state.log, **changes))
        if args.json:
            print(json.dumps(row))
        else:
            print(f"{row['log']}: {row['state']} priority={row['priority']} pinned={row['pinned']}")
    return 0


def model_update_command(args: argparse.Namespace) -> int:
    """Check for a new model once; exit 0 if the latest verified model is installed."""
    from edge_agent.model_client import ModelClient
    from edge_agent.model_runtime import ModelSlot
    from shared.releases import ManifestSignatureError, TrustedKeys

    settings = _settings(args)
    edge = settings.edge
    if edge.model_name is None or not edge.model_keys:
        raise EdgeConfigError("model-update needs --model NAME and --model-key KEY (or settings)")
    slot = ModelSlot()
    with open_session(settings.zenoh) as session:
        client = ModelClient(
            session,
            edge.model_name,
            TrustedKeys.parse(edge.model_keys),
            settings.spool_dir / MODELS_DIR,
            slot,
            timeout_s=edge.request_timeout_s,
            min_sequence=edge.model_min_release,
        )
        result = client.step()
    running = slot.current.version if slot.current is not None else None
    doc = {"outcome": result.outcome, "version": result.version, "running": running,
           "error": result.error}  # fmt: skip
    print(json.dumps(doc) if args.json else
          f"model {edge.model_name}: {result.outcome} {result.version or ''} "
          f"(running {running or 'nothing'}) {result.error}".rstrip())  # fmt: skip
    if result.outcome == "refused":
        invalid = result.cause is not None and issubclass(result.cause, InvalidInputError)
        refused = InvalidInputError if invalid else ManifestSignatureError  # a malformed offer: 3
        raise refused(f"model {edge.model_name}: refused: {result.error}")
    if result.outcome == "failed":
        raise UnavailableError(f"model {edge.model_name}: {result.error}")
    if result.outcome == "none":
        raise NotFoundError(f"model {edge.model_name}: {result.error}")
    return 0


def fed_update_command(args: argparse.Namespace) -> int:
    """Answer the open federated round once with the installed model; exit 0 unless refused or
    failed (no round, or a round this vehicle must skip, is not an error)."""
    from edge_agent.federated import FederatedClient
    from edge_agent.model_client import ModelClient
    from edge_agent.model_runtime import ModelSlot
    from shared.errors import RefusedError
    from shared.releases import TrustedKeys

    settings = _settings(args)
    edge = settings.edge
    if edge.model_name is None or not edge.model_keys:
        raise EdgeConfigError("fed-update needs --model NAME and --model-key KEY (or settings)")
    signer = vehicle_signer(edge)
    trusted = TrustedKeys.parse(edge.model_keys)
    slot = ModelSlot()
    installed = ModelClient(None, edge.model_name, trusted, settings.spool_dir / MODELS_DIR, slot,
                            min_sequence=edge.model_min_release)  # fmt: skip
    if installed.load_local() is None:
        why = installed.status.last_error or "none installed"
        raise NotFoundError(f"model {edge.model_name}: no usable installed model ({why}); "
                            "run `visc edge model-update` first")  # fmt: skip
    with open_session(settings.zenoh) as session:
        client = FederatedClient(
            session, signer, edge.model_name, trusted, _spool(settings), lambda: slot.current,
            topics=edge.topics, retry=RetryPolicy.from_settings(settings.retry),
            round_timeout_s=edge.fed_round_timeout_s, request_timeout_s=edge.request_timeout_s,
            max_pairs=edge.fed_max_pairs, threads=edge.fed_threads,
        )  # fmt: skip
        result = client.step()
    answer = result.answer
    if args.json:
        doc = {"outcome": result.outcome, "round": result.round, "detail": result.detail,
               "answer": answer.model_dump() if answer is not None else None}  # fmt: skip
        print(json.dumps(doc))
    else:
        print(f"model {edge.model_name}: {result.describe()}")
    if result.outcome == "refused":
        raise RefusedError(f"model {edge.model_name}: {result.detail}")
    if result.outcome == "failed":
        raise UnavailableError(f"model {edge.model_name}: {result.detail}")
    return 0


def model_release_command(args: argparse.Namespace) -> int:
    """Print the accepted release state of the model; with ``--clear`` move a corrupt one
    aside (exit 6 when it is not corrupt)."""
    from edge_agent.release_state import clear_release_state, read_release_state

    settings = _settings(args)
    name = settings.edge.model_name
    if name is None:
        raise EdgeConfigError("model-release needs --model NAME (or edge.model_name)")
    folder = settings.spool_dir / MODELS_DIR / name
    moved = clear_release_state(folder, name) if args.clear else None
    state = read_release_state(folder, name)
    accepted = state.accepted
    doc = {"model": name, "sequence": state.sequence, "corrupt": state.corrupt,
           "version": accepted.version if accepted is not None else None,
           "cleared": str(moved) if moved is not None else None}  # fmt: skip
    if args.json:
        print(json.dumps(doc))
        return 0
    if moved is not None:
        print(f"model {name}: moved the corrupt release state aside to {moved}")
    if state.corrupt:
        print(f"model {name}: release state corrupt, every release is refused: {state.corrupt}")
    elif accepted is None:
        print(f"model {name}: no release accepted yet (minimum {settings.edge.model_min_release})")
    else:
        print(f"model {name}: release {accepted.sequence} accepted ({accepted.version})")
    return 0
