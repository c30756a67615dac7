"""Real ``visc`` processes for the edge end-to-end tests: router, ingest, vehicles, edges.

The ingest signs its replies with a key made here (``ingest.key``, as ``visc ingest keygen``
makes it); every edge trusts its ``ingest.key.pub`` (``--ingest-key``).

Each process writes its output to a file (never a pipe that could fill); tests wait on the
files' contents and on the spool's state sidecars, never on fixed sleeps.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from edge_agent.spool import Spool
from shared.catalog import open_catalog
from shared.config import CatalogSettings
from shared.protocol import generate_keypair, save_private_key
from shared.releases import write_signing_key
from tests.servers.visc import Process, free_endpoint, visc


class Fleet:
    """A router, an ingest service and its store, and vehicles provisioned with keys."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.endpoint = free_endpoint()
        self.backend = root / "fleet"
        self.reply_key, self.reply_pub, _ = write_signing_key(root / "ingest.key")
        self.router = Process("router", root / "router", ["router", "--listen", self.endpoint])
        self.ingest = Process(
            "ingest",
            self.backend,
            ["ingest", "--mode", "client", "--connect", self.endpoint, "--no-metrics",
             "--reply-key", str(self.reply_key)],
        )  # fmt: skip
        self.edges: dict[str, Process] = {}

    def start(self) -> Fleet:
        self.router.start("router_started")
        self.ingest.start("ingest_started")
        return self

    def add_vehicle(self, vehicle: str, *, cli: bool = False) -> Path:
        """Provision ``vehicle``: ``visc vehicle add`` with ``cli``, else the same in-process."""
        key = self.root / f"{vehicle}.key"
        if cli:
            done = visc(self.backend, "vehicle", "add", vehicle, "--key-out", str(key))
            assert done.returncode == 0, done.stderr
            return key
        private, public = generate_keypair()
        save_private_key(key, private)
        catalog = open_catalog(CatalogSettings(url=f"sqlite:///{self.backend / 'catalog.sqlite'}"))
        try:
            catalog.add_vehicle(vehicle, public)
        finally:
            catalog.close()
        return key

    def spool(self, vehicle: str) -> Path:
        return self.root / vehicle / "spool"

    def edge(self, vehicle: str, *, cli: bool = False, **settings: object) -> Process:
        key = self.add_vehicle(vehicle, cli=cli)
        args = ["edge", "run", "--vehicle", vehicle, "--spool", str(self.spool(vehicle))]
        args += ["--private-key", str(key), "--connect", self.endpoint]
        args += ["--ingest-key", str(self.reply_pub)]
        defaults: dict[str, object] = {
            "edge__chunk_size": 16384,
            "edge__request_timeout_s": 2,
            "edge__telemetry_s": 0.5,
            "retry__initial_s": 0.1,
            "retry__max_delay_s": 0.5,
        }
        process = Process(f"edge-{vehicle}", self.root / vehicle, args, **{**defaults, **settings})
        self.edges[vehicle] = process
        return process

    def enqueue(self, vehicle: str, *files: Path) -> list[str]:
        """What ``visc edge upload`` does (tested on its own), in this process to save a start."""
        spool = Spool(self.spool(vehicle), vehicle, 16384)
        return [spool.add_file(f).log for f in files]

    def states(self, vehicle: str) -> dict[str, dict[str, Any]]:
        """The edge's state sidecars, read without touching the spool."""
        out = {}
        for sidecar in (self.spool(vehicle) / "ready").glob("*.json"):
            try:
                doc = json.loads(sidecar.read_text())
            except (OSError, ValueError):
                continue  # replaced while read
            out[doc["log"]] = doc
        return out

    def all_on_server(self, vehicle: str, logs: list[str]) -> bool:
        states = self.states(vehicle)
        return all(states.get(log, {}).get("state") in ("committed", "quarantined") for log in logs)

    def stored(self, vehicle: str) -> dict[str, str]:
        """sha256 of every object the store holds for ``vehicle``, by log id."""
        folder = self.backend / "store" / "logs" / vehicle
        return {
            p.name.removesuffix(".mcap"): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.glob("*.mcap"))
        }

    def stop(self) -> None:
        for p in [*self.edges.values(), self.ingest, self.router]:
            p.kill()


def running_fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    """One router and ingest service, stopped afterwards; a module makes it its fixture with
    ``fleet = pytest.fixture(scope="module")(running_fleet)`` (each test uses its own vehicles)."""
    running = Fleet(tmp_path_factory.mktemp("fleet")).start()
    try:
        yield running
    finally:
        running.stop()


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
