"""``visc demo``: the whole fleet loop on one machine, on the embedded defaults.

Every stage is a real process of the ``visc`` command — router, ingest, simulated vehicles,
labeler, trainer, model publishing and serving, a vehicle running the published model — talking
over Zenoh on loopback and sharing one data directory (SQLite catalog, file store), so the demo
exercises exactly the entry points an operator deploys. A stage whose command is not installed
yet is reported as missing, never faked.

The last stage is a federated round. The deploy stage's router and model server stay up, an
ingest service joins them, and every demo vehicle starts again as a daemon on the spool it drove
into (``visc edge run --federated``, fast model and round polling), with no sensor source: it
fetches and installs the published model like any vehicle, then answers the round that
``visc train round`` opens with its own recorded radar segments (they stay in ``ready/`` after
upload), so all ``--vehicles`` take part. Daemons rather than one-shot ``visc edge fed-update``
calls, because they need no ordering (a vehicle that polls before its model is installed, or
before the round is open, just asks again a second later), they are what a vehicle runs in
production, and their model polling then shows the fleet picking up the promoted average. The
deploy vehicle's spool is not used: it holds the held-out drive the round is scored on, which no
vehicle may train on. A round rejected by the gate is a legitimate outcome (the fleet stays on
the previous version); any other failure fails the demo.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import closing, contextmanager
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from shared.catalog import open_catalog
from shared.cli import ENTRY_POINT_GROUP, settings_from_args
from shared.config import Settings, child_environment, load_settings
from shared.errors import GateError, NotFoundError, UnavailableError
from shared.labels import SUFFIX as SHARD_SUFFIX
from shared.store import open_store

VISC = [sys.executable, "-m", "shared.cli"]
STOP_GRACE_S = 15.0
MODEL_NAME = "radar-flow"
# A demo-sized round: the drives are short and the machine small. Each vehicle trains
# FED_LOCAL_STEPS steps on at most FED_MAX_PAIRS of its radar frame pairs (the round's signed
# max_pairs; its L_self is measured over them before and after, so they set most of the cost).
FED_LOCAL_STEPS = 10
FED_MIN_PAIRS = 16
FED_MAX_PAIRS = 64
# The round's deadline (fewer updates by then and it is abandoned): vehicles start, fetch the
# model and train at once, ~10 s each on an idle 2-core machine; a wide margin for load.
FED_DURATION_S = 60.0
FED_PER_VEHICLE_S = 20.0
FED_PUBLISH_S = 120.0  # after the deadline: aggregate, evaluate on the held-out drive, publish
ROUND_PROMOTED, ROUND_REJECTED, ROUND_ABANDONED = 0, GateError.exit_code, NotFoundError.exit_code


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


class Demo:
    """The processes of one demo run, their log files and the shared data directory."""

    def __init__(self, work: Path, available: set[str]) -> None:
        self.work = work
        self.available = available
        self.missing: list[str] = []
        self.background: list[tuple[str, subprocess.Popen[bytes]]] = []
        (work / "logs").mkdir(parents=True, exist_ok=True)

    def base(self) -> list[str]:
        return [*VISC, "--data-dir", str(self.work)]

    def has(self, command: str, stage: str) -> bool:
        if command in self.available:
            return True
        print(f"demo: {stage}: not built yet (`visc {command}` is missing)", flush=True)
        self.missing.append(stage)
        return False

    def run(self, stage: str, args: Sequence[str], env: dict[str, str] | None = None) -> str:
        """Run one ``visc`` command to completion; its output goes to logs/STAGE.log."""
        log = self.work / "logs" / f"{stage}.log"
        started = time.monotonic()
        with log.open("ab") as out:
            result = subprocess.run(
                [*self.base(), *args], stdout=subprocess.PIPE, stderr=out, env=env, check=False
            )
            out.write(result.stdout)
        if result.returncode != 0:
            raise GateError(f"{stage} failed (exit {result.returncode}); see {log}\n{_tail(log)}")
        print(f"demo: {stage}: done in {time.monotonic() - started:.1f} s", flush=True)
        return result.stdout.decode()

    def start(
        self,
        name: str,
        args: Sequence[str],
        env: dict[str, str] | None = None,
        stdout: Path | None = None,
    ) -> None:
        """Start a long-running ``visc`` process; it is stopped when the demo ends.

        Its stderr goes to logs/NAME.log, and so does its stdout unless ``stdout`` names a file.
        """
        log = (self.work / "logs" / f"{name}.log").open("ab")
        out = log if stdout is None else stdout.open("wb")
        proc = subprocess.Popen([*self.base(), *args], stdout=out, stderr=log, env=env)
        self.background.append((name, proc))

    def wait_exit(self, name: str, timeout_s: float) -> int:
        """Wait until background process ``name`` exits (the others must stay up); its code."""
        proc = next(p for n, p in self.background if n == name)
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None:
            self.check_alive(skip=name)
            if time.monotonic() > deadline:
                log = self.work / "logs" / f"{name}.log"
                raise UnavailableError(
                    f"demo: gave up waiting for {name} to finish after {timeout_s:.0f} s; "
                    f"see {log}\n{_tail(log)}"
                )
            time.sleep(0.5)
        self.background = [(n, p) for n, p in self.background if p is not proc]
        return proc.returncode

    def wait_for_event(self, name: str, event_name: str, timeout_s: float = 120.0) -> None:
        """Wait until background process ``name`` has logged the event ``event_name``."""
        log = self.work / "logs" / f"{name}.log"

        def logged() -> bool:
            return log.exists() and f" {event_name}" in log.read_text(errors="replace")

        _wait(f"{name} to log {event_name}", logged, timeout_s, self)

    def check_alive(self, skip: str | None = None) -> None:
        for name, proc in self.background:
            if name != skip and proc.poll() is not None:
                log = self.work / "logs" / f"{name}.log"
                raise GateError(f"{name} exited with {proc.returncode}; see {log}\n{_tail(log)}")

    def stop(self, names: set[str] | None = None) -> None:
        """SIGTERM the named (default: all) background processes, then wait or kill."""
        chosen = [(n, p) for n, p in self.background if names is None or n in names]
        for _, proc in chosen:
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + STOP_GRACE_S
        for _, proc in chosen:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.background = [(n, p) for n, p in self.background if (n, p) not in chosen]


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _wait(what: str, done: Callable[[], bool], timeout_s: float, demo: Demo) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        demo.check_alive()
        if time.monotonic() > deadline:
            raise UnavailableError(f"demo: gave up waiting for {what} after {timeout_s:.0f} s")
        time.sleep(1.0)


@contextmanager
def _fleet(demo: Demo) -> Iterator[Demo]:
    try:
        yield demo
    finally:
        demo.stop()


def run(args: argparse.Namespace) -> int:
    """Run every stage that exists, in order; fail on the first stage that fails."""
    settings = settings_from_args(args)
    work = (args.workdir or settings.data_dir / "demo").expanduser().resolve()
    if work.exists():
        shutil.rmtree(work)
    available = {entry.name for entry in entry_points(group=ENTRY_POINT_GROUP)}
    vehicles = [f"sim-car-{i:03d}" for i in range(args.vehicles)]
    with _fleet(Demo(work, available)) as demo:
        print(f"demo: {len(vehicles)} vehicles, {args.seconds:g} s drives, state in {work}")
        endpoint = f"tcp/127.0.0.1:{_free_port()}"
        if demo.has("vehicle", "provision"):
            for vehicle in vehicles:
                key = work / "keys" / f"{vehicle}.key"
                demo.run("provision", ["vehicle", "add", vehicle, "--key-out", str(key)])
        uploaded = False
        if demo.has("router", "router") and demo.has("ingest", "ingest"):
            demo.start("router", ["router", "--listen", endpoint])
            demo.wait_for_event("router", "router_started")
            ingest = ["ingest", "--mode", "client", "--connect", endpoint, "--no-metrics"]
            demo.start("ingest", [*ingest, "--staging-dir", str(work / "staging")])
            demo.wait_for_event("ingest", "ingest_started")
            if demo.has("edge", "vehicles"):
                _drive_and_upload(demo, vehicles, endpoint, args)
                uploaded = True
            demo.stop({"ingest", "router"})
        if demo.has("label", "label"):
            demo.run("label", ["label", "--worker", "--until-empty"])
        trained = None
        if uploaded and demo.has("train", "train"):
            trained = _train_and_evaluate(demo, args)
        if trained is not None and demo.has("model", "publish"):
            _publish_and_deploy(demo, *trained, vehicles)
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
                "--connect", endpoint,
            ],
            env=env,
        )  # fmt: skip

    def all_committed() -> bool:
        return all(_spool_done(demo, vehicle) for vehicle in vehicles)

    _wait("every vehicle's logs to be committed", all_committed, args.timeout, demo)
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


def _train_and_evaluate(demo: Demo, args: argparse.Namespace) -> tuple[Path, Path]:
    """Train on the fleet's stored logs, then evaluate on a held-out simulated drive.

    Returns:
        The run folder and the held-out drive's folder.
    """
    fleet = demo.work / "fleet-logs"
    shards = 0
    with open_store(load_settings(overrides={"data_dir": demo.work}).store) as store:
        for info in store.list("logs/"):
            _, vehicle, name = info.key.split("/")
            (fleet / vehicle).mkdir(parents=True, exist_ok=True)
            store.get_file(info.key, fleet / vehicle / name)
        for info in store.list("labels/"):  # labels/{labeler_version}/{vehicle}/{log}.npz
            *_, vehicle, name = info.key.split("/")
            if (fleet / vehicle).is_dir():
                store.get_file(info.key, fleet / vehicle / f"{Path(name).stem}{SHARD_SUFFIX}")
                shards += 1
    supervision = "visc" if shards else "self"
    if supervision == "self":
        print("demo: train: no label shards (labeler missing): self-supervised training")
    else:
        print(f"demo: train: VISC pseudo-labels from {shards} label shards")
    run_dir = demo.work / "runs" / supervision
    demo.run(
        "train",
        [
            "train", "flow", "--data", str(fleet), "--supervision", supervision,
            "--out", str(run_dir), "--steps", str(args.train_steps), "--seed", str(args.seed),
        ],
    )  # fmt: skip
    held_out = demo.work / "held-out"
    demo.run(
        "held-out-drive",
        [
            "sim", "--scenario", "urban-car", "--seconds", "8",
            "--seed", str(args.seed + 1000), "--out", str(held_out),
        ],
    )  # fmt: skip
    table = demo.run("evaluate", ["eval", "flow", "--model", str(run_dir), "--data", str(held_out)])
    print(table, end="")
    return run_dir, held_out


def _publish_and_deploy(demo: Demo, run_dir: Path, held_out: Path, vehicles: list[str]) -> None:
    """Gate, sign and publish the trained model; serve it; a vehicle fetches, verifies,
    hot-swaps and runs it on the held-out drive's radar; then the fleet runs a federated round."""
    key = demo.work / "keys" / "model-signing.key"
    demo.run("model-keygen", ["model", "keygen", "--out", str(key)])
    published = demo.run(
        "publish",
        ["model", "publish", str(run_dir), "--name", MODEL_NAME, "--key", str(key),
         "--eval-data", str(held_out)],
    )  # fmt: skip
    print(f"demo: publish: {published.strip()}")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    demo.start("model-router", ["router", "--listen", endpoint])
    demo.wait_for_event("model-router", "router_started")
    demo.start("model-server", ["model", "serve", "--connect", endpoint])
    demo.wait_for_event("model-server", "model_server_started")
    vehicle = vehicles[0]
    name = f"{vehicle}-model"
    drives = sorted(str(p) for p in held_out.rglob("*.mcap"))
    demo.start(
        name,
        [
            "edge", "run", "--vehicle", vehicle, "--spool", str(demo.work / "spool-model"),
            "--replay", *drives, "--private-key", str(demo.work / "keys" / f"{vehicle}.key"),
            "--connect", endpoint, "--model", MODEL_NAME, "--model-key", f"{key}.pub",
        ],
        env=child_environment({"VISC_EDGE__MODEL_POLL_S": "1"}),
    )  # fmt: skip
    started = time.monotonic()
    demo.wait_for_event(name, "model_updated")
    demo.wait_for_event(name, "inference")
    log = (demo.work / "logs" / f"{name}.log").read_text(errors="replace").splitlines()
    for wanted in (" model_updated ", " inference "):
        line = next(x for x in log if wanted in x)
        print(f"demo: vehicle {vehicle}:{line.split(':', 3)[-1]}")
    print(f"demo: deploy: fetched, verified, swapped and ran in {time.monotonic() - started:.1f} s")
    demo.stop({name})
    _federated_round(demo, endpoint, key, held_out, vehicles)
    demo.stop({"model-server", "model-router"})


def _federated_round(
    demo: Demo, endpoint: str, key: Path, held_out: Path, vehicles: list[str]
) -> None:
    """Every vehicle answers one round on its own spool; FedAvg; gate; the fleet updates."""
    print("demo: federated round: each vehicle fine-tunes the model on its own radar", flush=True)
    started = time.monotonic()
    with closing(open_catalog(_settings(demo).catalog)) as catalog:
        base = catalog.latest_promoted(MODEL_NAME)
    if base is None:
        raise GateError(f"demo: federated round: no promoted {MODEL_NAME} to start from")
    ingest = ["ingest", "--mode", "client", "--connect", endpoint, "--no-metrics"]
    # Ingest, the vehicles and the round start together: a vehicle sends only after it has
    # fetched the model and trained, and a request before ingest is up is retried.
    demo.start("round-ingest", [*ingest, "--staging-dir", str(demo.work / "staging")])
    env = child_environment({"VISC_EDGE__MODEL_POLL_S": "1", "VISC_EDGE__FED_POLL_S": "1"})
    daemons = [f"{vehicle}-fed" for vehicle in vehicles]
    for vehicle, name in zip(vehicles, daemons, strict=True):
        demo.start(
            name,
            [
                "edge", "run", "--vehicle", vehicle, "--spool", str(demo.work / "spool" / vehicle),
                "--private-key", str(demo.work / "keys" / f"{vehicle}.key"),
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
            "--min-pairs", str(FED_MIN_PAIRS), "--max-pairs", str(FED_MAX_PAIRS),
            "--connect", endpoint, "--json",
        ],
        stdout=result,
    )  # fmt: skip
    demo.wait_for_event("round-ingest", "ingest_started")
    code = demo.wait_exit("round", duration + FED_PUBLISH_S)
    log = demo.work / "logs" / "round.log"
    doc = _round_result(result)
    if code not in (ROUND_PROMOTED, ROUND_REJECTED) and not _left_out(code, doc):
        answers = "".join(
            f"\n{vehicle}: {_answer_line(_latest_answer(demo, vehicle))}; last round event: "
            f"{_last_fed_event(demo, name)}"
            for vehicle, name in zip(vehicles, daemons, strict=True)
        )
        raise GateError(
            f"federated round failed (exit {code}); see {log}\n{_tail(log)}\nvehicles:{answers}"
        )
    if doc is None:
        raise GateError(f"federated round: no result in {result}; see {log}\n{_tail(log)}")
    for vehicle in vehicles:
        answer = demo.work / "spool" / vehicle / "fed" / f"{doc['round']}.json"
        print(f"demo: vehicle {vehicle}: {_answer_line(answer)}")
    print(f"demo: round {doc['round']}: {_round_line(doc, base.version, base.metrics)}")
    summary = doc["summary"]
    if code == ROUND_REJECTED:
        print(f"demo: federated round: rejected by the gate; the fleet stays on {base.version}")
    elif code == ROUND_ABANDONED:
        print(f"demo: federated round: updates left out at aggregation "
              f"({summary['refused']}); the fleet stays on {base.version}")  # fmt: skip
    elif doc["outcome"] == "promoted":
        line = _wait_model_updated(demo, daemons, str(summary["candidate"]))
        print(f"demo: vehicle {line}")
    else:  # "unchanged": these averaged weights were published before
        print(f"demo: federated round: {doc['message']}")
    elapsed = time.monotonic() - started
    print(f"demo: federated round: {doc['outcome']} in {elapsed:.1f} s", flush=True)
    demo.stop({*daemons, "round-ingest"})


def _round_result(path: Path) -> dict[str, Any] | None:
    """What ``visc train round --json`` printed, None if nothing usable."""
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("summary"), dict) else None


def _left_out(code: int, doc: Mapping[str, Any] | None) -> bool:
    """A round abandoned because updates that arrived were left out when it aggregated them
    (failed the checks again, or outliers): the round's own safety rules, not a demo failure."""
    return code == ROUND_ABANDONED and doc is not None and bool(doc["summary"].get("refused"))


def _settings(demo: Demo) -> Settings:
    return load_settings(overrides={"data_dir": demo.work})


def _answer_line(path: Path) -> str:
    """What one vehicle did in the round, from its answer file (``SPOOL/fed/{round}.json``)."""
    try:
        answer: dict[str, Any] = json.loads(path.read_bytes())
    except FileNotFoundError:
        return "did not answer the round"
    except (OSError, ValueError) as err:
        return f"unreadable answer {path}: {err}"
    if answer.get("status") != "sent":
        return f"{answer.get('status')}: {answer.get('error', '')}".rstrip(": ")
    reply = answer.get("reply") or {}
    return (
        f"trained {answer['steps']} steps on {answer['n_pairs']} pairs in "
        f"{answer.get('train_s') or 0:.1f} s, L_self {answer['loss_before']:.4f} -> "
        f"{answer['loss_after']:.4f}, delta norm {answer.get('delta_norm') or 0:.4f}; sent "
        f"{answer['size']} bytes, stored at {reply.get('object_key', '?')}"
    )


def _round_line(doc: Mapping[str, Any], base_version: str, base_metrics: Mapping[str, Any]) -> str:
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


def _latest_answer(demo: Demo, vehicle: str) -> Path:
    """The vehicle's newest round answer file (round ids sort by time), or a missing path."""
    found = sorted((demo.work / "spool" / vehicle / "fed").glob("r-*.json"))
    return found[-1] if found else demo.work / "spool" / vehicle / "fed" / "none.json"


def _last_fed_event(demo: Demo, name: str) -> str:
    log = demo.work / "logs" / f"{name}.log"
    lines = [x for x in _tail(log, 10_000).splitlines() if " fed_" in x]
    return lines[-1].split(": ", 1)[-1] if lines else "no round event logged"


def _wait_model_updated(demo: Demo, daemons: list[str], version: str) -> str:
    """Wait until one of the ``daemons`` swaps to ``version``; ``NAME: the event``."""
    wanted = f" model_updated model={MODEL_NAME} version={version}"
    found: list[str] = []

    def updated() -> bool:
        for name in daemons:
            log = demo.work / "logs" / f"{name}.log"
            text = log.read_text(errors="replace") if log.exists() else ""
            line = next((x for x in text.splitlines() if wanted in x), None)
            if line is not None:
                found.append(f"{name.removesuffix('-fed')}:{line.split(':', 3)[-1]}")
                return True
        return False

    _wait(f"a vehicle to swap to {version}", updated, 60.0, demo)
    return found[0]
