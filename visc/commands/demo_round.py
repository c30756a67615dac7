"""The last stage of ``visc demo``: a federated VISC round.

The deploy stage's router and model server stay up, an
ingest service joins them, and every demo vehicle starts again as a daemon on the spool it drove
into (``visc edge run --federated``, fast model and round polling, ``edge.labelling`` on), with
no sensor source: it labels its own recorded segments (they stay in ``ready/`` after upload)
with the labeler's odometry and supervision, fetches and installs the published model like any
vehicle, then answers the round that ``visc train round --objective visc`` opens by training on
those label shards with the full VISC objective; only the weights leave it. All ``--vehicles``
take part (a vehicle still labelling skips a poll and answers at the next). Daemons rather
than one-shot ``visc edge fed-update`` calls, because they need no ordering (a vehicle that
polls before its model is installed, or before the round is open, just asks again a second
later), they are what a vehicle runs in production, and their model polling then shows the fleet
picking up the promoted average. The
deploy vehicle's spool is not used: it holds the held-out drive the round is scored on, which no
vehicle may train on. A round rejected by the gate is a legitimate outcome (the fleet stays on
the previous version); any other failure fails the demo.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from contextlib import closing
from pathlib import Path
from typing import Any

from edge_agent.status import VehicleStatus
from shared.catalog import open_catalog
from shared.config import Settings, child_environment, load_settings
from shared.errors import GateError, NotFoundError
from visc.commands.demo_edge import answer_line, edge_status, round_answer, wait_swapped
from visc.commands.demo_processes import INGEST_KEY, MODEL_NAME, Demo, tail

# A demo-sized round: the drives are short and the machine small. Each vehicle trains
# FED_LOCAL_STEPS steps on at most FED_MAX_PAIRS of its labelled frame pairs (the round's signed
# max_pairs; its loss is measured over them before and after, so they set most of the cost).
# FED_LOCAL_STEPS is chosen by the round gate's own rule (ROUND_GATE: EPE 1 % better, AccR and
# mIoU at most 0.01 worse) on six validation drives (urban-car seeds 9001-9006, 8 s like the
# held-out drive; never the held-out drive the gate scores) against the 60-step fleet model of
# a default demo (bench/demo_round_steps.py; BENCHMARKS.md "The demo and scale mode"): 10 steps
# pass on 2 of 6, 25 on 0, 50 on 5 (AccR -0.017 to +0.064: that model's errors sit around AccR's
# 0.1 m, so its AccR moves by whole frames), 75 and 100 on all 6; 100 is the best on every
# drive (EPE -30 to -37 %, AccR +0.26 to +0.36, mIoU +0.06 to +0.11). That choice was made at
# lr 1e-4 with batch 4 (`visc train round`'s defaults then); the demo keeps them, since the
# rules' defaults moved (lr 1e-3, batch 8: chosen for full-length drives) without a re-check on
# these validation drives.
FED_OBJECTIVE = "visc"
FED_LOCAL_STEPS = 100
FED_LEARNING_RATE = 1e-4
FED_BATCH_PAIRS = 4
FED_MIN_PAIRS = 16
FED_MAX_PAIRS = 64
# The round's deadline (fewer updates by then and it is abandoned): vehicles start, label their
# drives (~0.4 CPU-s per drive-s, BENCHMARKS.md "Labelling speed"), fetch the model and train
# (100 steps on 64 pairs: ~26 CPU-s, twice the 50 steps of BENCHMARKS.md "Local training"),
# ~50 s each on an idle 2-core machine. At a load average of 17 on 2 cores the second of two
# updates came 249 s after the round opened (make demo, 2026-12-21 00:09): a wide margin.
FED_DURATION_S = 120.0
FED_PER_VEHICLE_S = 120.0
FED_PUBLISH_S = 120.0  # after the deadline: aggregate, evaluate on the held-out drive, publish
ROUND_PROMOTED, ROUND_REJECTED, ROUND_ABANDONED = 0, GateError.exit_code, NotFoundError.exit_code


def federated_round(
    demo: Demo, endpoint: str, key: Path, held_out: Path, vehicles: list[str], seed: int
) -> None:
    """Every vehicle answers one round on its own spool; FedAvg; gate; the fleet updates.

    The round id comes from the demo's ``--seed`` (it seeds each vehicle's local training), so
    the same demo command gives the same round and the same outcome.
    """
    print("demo: federated VISC round: each vehicle labels its own drives and fine-tunes the "
          "model on them; only weights leave it", flush=True)  # fmt: skip
    started = time.monotonic()
    with closing(open_catalog(demo_settings(demo).catalog)) as catalog:
        base = catalog.latest_promoted(MODEL_NAME)
    if base is None:
        raise GateError(f"demo: federated round: no promoted {MODEL_NAME} to start from")
    ingest = ["ingest", "--mode", "client", "--connect", endpoint, "--no-metrics",
              "--reply-key", str(demo.work / INGEST_KEY)]  # fmt: skip
    # Ingest, the vehicles and the round start together: a vehicle sends only after it has
    # fetched the model and trained, and a request before ingest is up is retried.
    demo.start("round-ingest", [*ingest, "--staging-dir", str(demo.work / "staging")])
    env = child_environment({"VISC_EDGE__MODEL_POLL_S": "1", "VISC_EDGE__FED_POLL_S": "1",
                             "VISC_EDGE__LABELLING__ENABLED": "true",
                             "VISC_EDGE__LABELLING__POLL_S": "1"})  # fmt: skip
    daemons = [f"{vehicle}-fed" for vehicle in vehicles]
    for vehicle, name in zip(vehicles, daemons, strict=True):
        demo.start(
            name,
            [
                "edge", "run", "--vehicle", vehicle, "--spool", str(demo.work / "spool" / vehicle),
                "--private-key", str(demo.work / "keys" / f"{vehicle}.key"),
                "--ingest-key", f"{demo.work / INGEST_KEY}.pub",
                "--connect", endpoint, "--model", MODEL_NAME, "--model-key", f"{key}.pub",
                "--federated",
            ],
            env=env,
        )  # fmt: skip
    result = demo.work / "logs" / "round.json"
    duration = FED_DURATION_S + FED_PER_VEHICLE_S * len(vehicles)
    demo.start(
        "round",
        [
            "train", "round", "--model", MODEL_NAME, "--key", str(key),
            "--eval-data", str(held_out), "--min-updates", str(len(vehicles)),
            "--duration", f"{duration:g}", "--local-steps", str(FED_LOCAL_STEPS),
            "--learning-rate", f"{FED_LEARNING_RATE:g}", "--batch-pairs", str(FED_BATCH_PAIRS),
            "--min-pairs", str(FED_MIN_PAIRS), "--max-pairs", str(FED_MAX_PAIRS),
            "--objective", FED_OBJECTIVE, "--round-id", f"demo-s{seed}", "--connect", endpoint,
            "--json",
        ],
        stdout=result,
    )  # fmt: skip
    demo.wait_for_event("round-ingest", "ingest_started")
    code = demo.wait_exit("round", duration + FED_PUBLISH_S)
    log = demo.work / "logs" / "round.log"
    doc = round_result(result)
    spools = {vehicle: demo.work / "spool" / vehicle for vehicle in vehicles}
    if code not in (ROUND_PROMOTED, ROUND_REJECTED) and not left_out(code, doc):
        newest = {v: answer_line(edge_status(demo, v, s), None) for v, s in spools.items()}
        answers = "".join(
            f"\n{vehicle}: {newest[vehicle]}; last round event: {last_fed_event(demo, name)}"
            for vehicle, name in zip(vehicles, daemons, strict=True)
        )
        raise GateError(
            f"federated round failed (exit {code}); see {log}\n{tail(log)}\nvehicles:{answers}"
        )
    if doc is None:
        raise GateError(f"federated round: no result in {result}; see {log}\n{tail(log)}")
    for vehicle, spool in spools.items():
        status = edge_status(demo, vehicle, spool)
        print(f"demo: vehicle {vehicle}: {answer_line(status, doc['round'])}")
        print(f"demo: vehicle {vehicle}: {kept_line(status, doc['round'])}")
    print(f"demo: round {doc['round']}: {round_line(doc, base.version, base.metrics)}")
    summary = doc["summary"]
    if code == ROUND_REJECTED:
        print(f"demo: federated round: rejected by the gate; the fleet stays on {base.version}")
    elif code == ROUND_ABANDONED:
        print(f"demo: federated round: updates left out at aggregation "
              f"({summary['refused']}); the fleet stays on {base.version}")  # fmt: skip
    elif doc["outcome"] == "promoted":
        print(f"demo: vehicle {wait_swapped(demo, spools, str(summary['candidate']))}")
    else:  # "unchanged": these averaged weights were published before
        print(f"demo: federated round: {doc['message']}")
    elapsed = time.monotonic() - started
    print(f"demo: federated round: {doc['outcome']} in {elapsed:.1f} s", flush=True)
    demo.stop({*daemons, "round-ingest"})


def kept_line(status: VehicleStatus | None, round_id: str) -> str:
    """What the vehicle sent for the round against what stayed on it (logs, label shards)."""
    if status is None:
        return "no status (`visc edge status` failed)"
    answer = round_answer(status, round_id)
    sent = answer.size if answer is not None else 0
    logs = sum(count.bytes for count in status.queue.by_state.values())
    shards = status.labelling.shard_bytes
    share = f" ({sent / (logs + shards):.2%} of them)" if logs + shards else ""
    return (
        f"sent {sent:,} B of weights for the round{share}; kept {logs:,} B of logs "
        f"({status.queue.logs}, camera images included) and {shards:,} B of label shards "
        f"({status.labelling.labelled} logs labelled on board) (the logs were uploaded in the "
        "demo's upload stage; in the no-upload fleet mode they never are, docs/privacy.md)"
    )


def round_result(path: Path) -> dict[str, Any] | None:
    """What ``visc train round --json`` printed, None if nothing usable."""
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("summary"), dict) else None


def left_out(code: int, doc: Mapping[str, Any] | None) -> bool:
    """A round abandoned because updates that arrived were left out when it aggregated them
    (failed the checks again, or outliers): the round's own safety rules, not a demo failure."""
    return code == ROUND_ABANDONED and doc is not None and bool(doc["summary"].get("refused"))


def demo_settings(demo: Demo) -> Settings:
    return load_settings(overrides={"data_dir": demo.work})


def round_line(doc: Mapping[str, Any], base_version: str, base_metrics: Mapping[str, Any]) -> str:
    """The round's aggregate and outcome, from ``visc train round --json``."""
    summary = doc.get("summary") or {}
    agg = summary.get("aggregate") or {}
    norms = ", ".join(f"{v} {n:.4f}" for v, n in sorted((agg.get("delta_norms") or {}).items()))
    parts = [f"{len(agg['vehicles'])} vehicles, {agg.get('pairs', 0)} pairs"] if agg else []
    if norms:
        parts.append(f"delta norms {norms} (the average's {agg.get('delta_norm', 0.0):.4f})")
    metric = (summary.get("metrics") or {}).get("epe_m")
    if isinstance(metric, int | float) and isinstance(base_metrics.get("epe_m"), int | float):
        parts.append(f"EPE {metric:.4f} m vs {base_metrics['epe_m']:.4f} m of {base_version}")
    outcome = str(doc.get("outcome"))
    if outcome == "promoted":
        release = summary.get("release")
        parts.append(f"promoted {summary.get('candidate')} (release {release})")
    elif outcome == "rejected":
        parts.append(f"rejected: {doc.get('message')}")
    else:
        parts.append(f"{outcome}: {doc.get('message')}")
    return "; ".join(parts)


def last_fed_event(demo: Demo, name: str) -> str:
    """The daemon's last ``fed_*`` structured event (to say why a round failed)."""
    log = demo.work / "logs" / f"{name}.log"
    lines = [x for x in tail(log, 10_000).splitlines() if " fed_" in x]
    return lines[-1].split(": ", 1)[-1] if lines else "no round event logged"
