"""``visc demo``: the whole fleet loop on one machine, on the embedded defaults.

Every stage is a real process of the ``visc`` command — router, ingest, simulated vehicles,
labeler, the fleet trainer (``visc train fleet``: trains on the catalog's labelled logs, gates
and publishes), model serving, a vehicle running the published model — talking
over Zenoh on loopback and sharing one data directory (SQLite catalog, file store), so the demo
exercises exactly the entry points an operator deploys. A stage whose command is not installed
yet is reported as missing, never faked.

The stages are here; the processes they start are :mod:`visc.commands.demo_processes`, how it
watches the vehicles (only through the edge's public interfaces: ``visc edge status``, the
published inference summaries) is :mod:`visc.commands.demo_edge`, and the last stage, a
federated round, is :mod:`visc.commands.demo_round`.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import time
from collections.abc import Sequence
from contextlib import closing
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from shared.catalog import LogRecord, SplitPart, open_catalog
from shared.cli import ENTRY_POINT_GROUP, settings_from_args
from shared.config import child_environment
from shared.errors import GateError
from visc.commands.demo_edge import inference_line, wait_swapped, watching_inference
from visc.commands.demo_processes import (
    INGEST_KEY,
    MODEL_NAME,
    Demo,
    free_port,
    stopping_all,
    wait_for,
)
from visc.commands.demo_round import demo_settings, federated_round

#: The demo's fleet training rounds (``visc train fleet --round-id``): the first trains and
#: publishes, the second, as the next run of a schedule, finds nothing new and skips.
FIRST_FLEET_ROUND, SECOND_FLEET_ROUND = "demo-1", "demo-2"
#: The demo's fleet is a handful of logs (4 with the defaults) whose ids carry the wall clock
#: (``<vehicle>-<UTC second>-<seq>``), and so whose hashes, change with every run: the hash
#: rule would hold out a different log each run, training on a different 3 of 4, and the same
#: command would give another model (held-out drive EPE 0.0317 m holding out sim-car-001's
#: second segment, 0.0789 m holding out sim-car-000's first). So the demo records the split
#: itself before the first round (:func:`pinned_split`, by position, never by id); the trainer
#: keeps recorded sides. The fraction stays small for any log the demo did not pin.
DEMO_HOLDOUT_FRACTION = 0.01
#: The rule recorded beside the demo's pinned sides.
PINNED_RULE = "visc demo: the first vehicle's first segment held out (log ids carry the clock)"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``visc demo``."""
    parser = subparsers.add_parser("demo", help="run the whole fleet loop on this machine")
    parser.add_argument("--seconds", type=float, default=20.0, help="drive length per vehicle")
    parser.add_argument("--vehicles", type=int, default=2, help="simulated vehicles")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--train-steps", type=int, default=60, help="trainer optimiser steps")
    parser.add_argument("--timeout", type=float, default=600.0, help="give up on uploads after")
    parser.add_argument("--workdir", type=Path, help="default: DATA_DIR/demo (wiped first)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run every stage that exists, in order; fail on the first stage that fails."""
    settings = settings_from_args(args)
    work = (args.workdir or settings.data_dir / "demo").expanduser().resolve()
    if work.exists():
        shutil.rmtree(work)
    available = {entry.name for entry in entry_points(group=ENTRY_POINT_GROUP)}
    vehicles = [f"sim-car-{i:03d}" for i in range(args.vehicles)]
    with stopping_all(Demo(work, available)) as demo:
        print(f"demo: {len(vehicles)} vehicles, {args.seconds:g} s drives, state in {work}")
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        if demo.has("vehicle", "provision"):
            for vehicle in vehicles:
                key = work / "keys" / f"{vehicle}.key"
                demo.run("provision", ["vehicle", "add", vehicle, "--key-out", str(key)])
        uploaded = False
        if demo.has("router", "router") and demo.has("ingest", "ingest"):
            # the ingest signs its replies; the vehicles trust its public key only
            demo.run("ingest-keygen", ["ingest", "keygen", "--out", str(work / INGEST_KEY)])
            demo.start("router", ["router", "--listen", endpoint])
            demo.wait_for_event("router", "router_started")
            ingest = ["ingest", "--mode", "client", "--connect", endpoint, "--no-metrics",
                      "--reply-key", str(work / INGEST_KEY)]  # fmt: skip
            demo.start("ingest", [*ingest, "--staging-dir", str(work / "staging")])
            demo.wait_for_event("ingest", "ingest_started")
            if demo.has("edge", "vehicles"):
                _drive_and_upload(demo, vehicles, endpoint, args)
                uploaded = True
            demo.stop({"ingest", "router"})
        if demo.has("label", "label"):
            demo.run("label", ["label", "--worker", "--until-empty"])
        trained = None
        if uploaded and demo.has("train", "train") and demo.has("model", "publish"):
            trained = _train_on_fleet(demo, vehicles, args)
        if trained is not None:
            _deploy(demo, *trained, vehicles, args.seed)
        print(demo.run("status", ["status"]), end="")
    if demo.missing:
        print(f"demo: ran what exists; stages still to be built: {', '.join(demo.missing)}")
    print(f"demo: finished; state and process logs under {work}")
    return 0


def _drive_and_upload(
    demo: Demo, vehicles: list[str], endpoint: str, args: argparse.Namespace
) -> None:
    """Each vehicle simulates a drive, records segments and uploads them until committed."""
    print("demo: vehicles: simulate, record, spool and upload over Zenoh", flush=True)
    started = time.monotonic()
    env = child_environment({"VISC_EDGE__SEGMENT_S": str(max(5.0, args.seconds / 2))})
    for index, vehicle in enumerate(vehicles):
        spool = demo.work / "spool" / vehicle
        demo.start(
            vehicle,
            [
                "edge", "run", "--vehicle", vehicle, "--spool", str(spool),
                "--sim", f"{args.seconds:g}", "--sim-seed", str(args.seed + index), "--fast",
                "--private-key", str(demo.work / "keys" / f"{vehicle}.key"),
                "--ingest-key", f"{demo.work / INGEST_KEY}.pub", "--connect", endpoint,
            ],
            env=env,
        )  # fmt: skip

    def all_committed() -> bool:
        return all(_spool_done(demo, vehicle) for vehicle in vehicles)

    wait_for("every vehicle's logs to be committed", all_committed, args.timeout, demo)
    demo.stop(set(vehicles))
    print(f"demo: vehicles: every log committed in {time.monotonic() - started:.1f} s")


def _spool_done(demo: Demo, vehicle: str) -> bool:
    spool = demo.work / "spool" / vehicle
    result = subprocess.run(
        [*demo.base(), "edge", "queue", "--vehicle", vehicle, "--spool", str(spool), "--json"],
        capture_output=True,
        check=False,
    )
    if result.returncode != 0:
        return False
    queue: dict[str, Any] = json.loads(result.stdout)
    logs = queue["logs"]
    finished = {"committed", "quarantined"}
    return bool(logs) and not queue["recording"] and all(x["state"] in finished for x in logs)


def _train_on_fleet(demo: Demo, vehicles: list[str], args: argparse.Namespace) -> tuple[Path, Path]:
    """Train on the fleet's stored data with ``visc train fleet``, as a scheduled trainer does.

    The split is pinned first (:func:`pinned_split`), so the same command trains on the same
    logs. The first round (``demo-1``) trains on the catalog's labelled logs, scores the
    candidate on the fleet's held-out split and on a held-out simulated drive (``--eval-data``,
    recorded for the federated round's gate), and publishes it; a second run (``demo-2``), as
    the next tick of a schedule, must skip because nothing new was labelled since.

    Returns:
        The model-signing key and the held-out drive's folder.
    """
    key = demo.work / "keys" / "model-signing.key"
    demo.run("model-keygen", ["model", "keygen", "--out", str(key)])
    held_out = demo.work / "held-out"
    demo.run(
        "held-out-drive",
        [
            "sim", "--scenario", "urban-car", "--seconds", "8",
            "--seed", str(args.seed + 1000), "--out", str(held_out),
        ],
    )  # fmt: skip
    env = child_environment(
        {"VISC_TRAINER__FLEET__STEPS": str(args.train_steps),
         "VISC_TRAINER__FLEET__SEED": str(args.seed),
         "VISC_TRAINER__FLEET__HOLDOUT_FRACTION": str(DEMO_HOLDOUT_FRACTION)}
    )  # fmt: skip
    with closing(open_catalog(demo_settings(demo).catalog)) as db:
        logs = [log for vehicle in vehicles for log in db.list_logs(vehicle_id=vehicle)]
        db.record_split(pinned_split(logs, vehicles), PINNED_RULE)
    first = _fleet_round(demo, key, held_out, FIRST_FLEET_ROUND, env)
    summary = first["summary"]
    print(f"demo: train: {summary['train_logs']} training and {summary['holdout_logs']} "
          f"held-out fleet logs with {summary['labeler_version']} label shards")  # fmt: skip
    print(f"demo: train: {first['message']}")
    if first["outcome"] != "promoted":
        raise GateError(f"demo: train: fleet round {FIRST_FLEET_ROUND} promoted no model: "
                        f"{first['message']}")  # fmt: skip
    print(f"demo: evaluate: held-out drive: {_figures(summary['metrics'])}")
    again = _fleet_round(demo, key, held_out, SECOND_FLEET_ROUND, env)
    if again["outcome"] != "skipped":
        raise GateError(f"demo: train again: round {SECOND_FLEET_ROUND} should have skipped "
                        f"(nothing new since {FIRST_FLEET_ROUND}): {again['message']}")  # fmt: skip
    print(f"demo: train again: {again['message']}")
    return key, held_out


def pinned_split(
    logs: Sequence[LogRecord], vehicles: Sequence[str]
) -> list[tuple[str, str, SplitPart]]:
    """Every log's side by its place in the fleet, not its id: the first vehicle's earliest
    segment is held out, every other log trains.

    A vehicle's segments are ordered by their first message's stamp (one drive re-timed to
    the wall clock, so the order is the drive's); vehicles in ``vehicles``' order.
    """
    rank = {vehicle: i for i, vehicle in enumerate(vehicles)}
    ordered = sorted(
        (log for log in logs if log.vehicle_id in rank),
        key=lambda log: (rank[log.vehicle_id], log.start_ns, log.log_id),
    )
    return [
        (log.vehicle_id, log.log_id, SplitPart.HOLDOUT if i == 0 else SplitPart.TRAIN)
        for i, log in enumerate(ordered)
    ]


def _fleet_round(
    demo: Demo, key: Path, held_out: Path, round_id: str, env: dict[str, str]
) -> dict[str, Any]:
    """One ``visc train fleet --json`` round; its result document."""
    out = demo.run(
        f"train-fleet-{round_id}",
        [
            "train", "fleet", "--model", MODEL_NAME, "--key", str(key),
            "--eval-data", str(held_out), "--round-id", round_id, "--json",
        ],
        env=env,
    )  # fmt: skip
    doc: dict[str, Any] = json.loads(out)
    return doc


def _figures(metrics: dict[str, Any]) -> str:
    """The harness's figures of the held-out drive, as ``visc eval flow`` names them."""
    return (
        f"EPE {metrics['epe_m']:.4f} m, AccS {metrics['acc_s']:.3f}, AccR {metrics['acc_r']:.3f}, "
        f"RTE {metrics['rte_m']:.4f} m, RAE {metrics['rae_deg']:.3f} deg, mIoU "
        f"{metrics['miou']:.3f} ({metrics['pairs']} pairs)"
    )


def _deploy(demo: Demo, key: Path, held_out: Path, vehicles: list[str], seed: int) -> None:
    """Serve the promoted model; a vehicle fetches, verifies, hot-swaps and runs it on the
    held-out drive's radar; then the fleet runs a federated round."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    demo.start("model-router", ["router", "--listen", endpoint])
    demo.wait_for_event("model-router", "router_started")
    demo.start("model-server", ["model", "serve", "--connect", endpoint])
    demo.wait_for_event("model-server", "model_server_started")
    with closing(open_catalog(demo_settings(demo).catalog)) as db:
        promoted = db.latest_promoted(MODEL_NAME)
    if promoted is None:
        raise GateError(f"demo: deploy: the fleet round promoted no {MODEL_NAME}")
    vehicle, spool = vehicles[0], demo.work / "spool-model"
    name = f"{vehicle}-model"
    drives = sorted(str(p) for p in held_out.rglob("*.mcap"))
    # Subscribed before the vehicle starts, so its first summaries are seen.
    with watching_inference(endpoint, vehicle) as inference:
        demo.start(
            name,
            [
                "edge", "run", "--vehicle", vehicle, "--spool", str(spool),
                "--replay", *drives, "--private-key", str(demo.work / "keys" / f"{vehicle}.key"),
                "--ingest-key", f"{demo.work / INGEST_KEY}.pub",
                "--connect", endpoint, "--model", MODEL_NAME, "--model-key", f"{key}.pub",
            ],
            env=child_environment({"VISC_EDGE__MODEL_POLL_S": "1"}),
        )  # fmt: skip
        started = time.monotonic()
        swapped = wait_swapped(demo, {vehicle: spool}, promoted.version, timeout_s=120.0)
        print(f"demo: vehicle {swapped}")
        summary = inference.wait(demo, vehicle, promoted.version)
    print(f"demo: vehicle {vehicle}: {inference_line(summary)}")
    print(f"demo: deploy: fetched, verified, swapped and ran in {time.monotonic() - started:.1f} s")
    demo.stop({name})
    federated_round(demo, endpoint, key, held_out, vehicles, seed)
    demo.stop({"model-server", "model-router"})
