"""How ``visc demo`` watches its vehicles: only through the edge's public interfaces.

A vehicle's state (round answers, the model version it runs) comes from
``visc edge status --json`` (:mod:`edge_agent.status`), run like any operator would; what its
model infers comes from the summaries it publishes at ``visc/v1/fleet/{vehicle}/inference``.
The demo never opens a spool's own files.
"""

from __future__ import annotations

import json
import subprocess
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zenoh

from edge_agent.status import RoundAnswer, VehicleStatus
from shared.config import ZenohSettings
from shared.errors import VISCError
from shared.transport.keys import fleet_key
from shared.transport.messages import decode_json
from shared.transport.session import open_session
from visc.commands.demo_processes import MODEL_NAME, Demo, wait_for


def edge_status(demo: Demo, vehicle: str, spool: Path) -> VehicleStatus | None:
    """``visc edge status --json`` of the vehicle's spool, None when it fails now."""
    result = subprocess.run(
        [*demo.base(), "edge", "status", "--vehicle", vehicle, "--spool", str(spool),
         "--model", MODEL_NAME, "--json"],
        capture_output=True,
        check=False,
    )  # fmt: skip
    return VehicleStatus.from_json(result.stdout) if result.returncode == 0 else None


def answer_line(status: VehicleStatus | None, round_id: str | None) -> str:
    """What one vehicle did in round ``round_id`` (None: its newest), as its status says."""
    if status is None:
        return "no status (`visc edge status` failed)"
    answer = round_answer(status, round_id)
    return answer.describe() if answer is not None else "did not answer the round"


def round_answer(status: VehicleStatus | None, round_id: str | None) -> RoundAnswer | None:
    """The vehicle's answer to ``round_id`` (None: its newest answer), None when there is none."""
    rounds = status.rounds if status is not None else ()
    return next((a for a in rounds if round_id is None or a.round == round_id), None)


def swap_line(status: VehicleStatus | None, version: str) -> str | None:
    """``swapped to NAME VERSION (release N accepted)`` once the vehicle's current version is
    ``version``, None before."""
    model = status.model(MODEL_NAME) if status is not None else None
    if model is None or model.current != version:
        return None
    return f"swapped to {MODEL_NAME} {version} (release {model.release_sequence} accepted)"


def wait_swapped(
    demo: Demo, spools: Mapping[str, Path], version: str, timeout_s: float = 60.0
) -> str:
    """Poll each vehicle's status until one runs ``version``; ``VEHICLE: swapped to ...``."""
    found: list[str] = []

    def swapped() -> bool:
        for vehicle, spool in spools.items():
            line = swap_line(edge_status(demo, vehicle, spool), version)
            if line is not None:
                found.append(f"{vehicle}: {line}")
                return True
        return False

    wait_for(f"a vehicle to swap to {version}", swapped, timeout_s, demo)
    return found[0]


class InferenceWatch:
    """The inference summaries one vehicle publishes, as they arrive."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.summaries: list[dict[str, Any]] = []

    def take(self, sample: zenoh.Sample) -> None:
        try:
            doc = decode_json(sample.payload.to_bytes(), "inference summary")
        except VISCError:
            return  # not a summary: the demo only shows those that are
        if isinstance(doc, dict):
            with self._lock:
                self.summaries.append(doc)

    def first(self, version: str) -> dict[str, Any] | None:
        """The first summary of a run of ``version``, None before one came."""
        with self._lock:
            return next((s for s in self.summaries if s.get("version") == version), None)

    def wait(
        self, demo: Demo, vehicle: str, version: str, timeout_s: float = 120.0
    ) -> dict[str, Any]:
        """The first summary of ``version``, once one came."""
        found: list[dict[str, Any]] = []

        def ran() -> bool:
            summary = self.first(version)
            found.extend([summary] if summary is not None else [])
            return bool(found)

        wait_for(f"{vehicle} to publish an inference of {version}", ran, timeout_s, demo)
        return found[0]


@contextmanager
def watching_inference(endpoint: str, vehicle: str) -> Iterator[InferenceWatch]:
    """Subscribe to ``vehicle``'s inference summaries on the router at ``endpoint``."""
    watch = InferenceWatch()
    with open_session(ZenohSettings(mode="client", connect=[endpoint])) as session:
        subscriber = session.declare_subscriber(fleet_key(vehicle, "inference"), watch.take)
        try:
            yield watch
        finally:
            subscriber.undeclare()


def inference_line(summary: Mapping[str, Any]) -> str:
    """``inference vehicle=... model=... version=... key=value ...`` of one summary (its schema
    field left out)."""
    first = [k for k in ("vehicle", "model", "version") if k in summary]
    keys = first + sorted(k for k in summary if k not in first and k != "v")
    values = {k: json.dumps(v) if isinstance(v, list) else v for k, v in summary.items()}
    return "inference " + " ".join(f"{k}={values[k]}" for k in keys)
