"""One fleet site on loopback for the attack cases: a router, the ingest service, real vehicles.

The router runs with the shipped defaults and no ACL (the one-machine set-up and the demo), the
ingest service has a real SQLite catalog and a file store, and each legitimate vehicle is the
edge agent's own spool, uploader and ingest client, trusting the ingest's reply key (as
``visc vehicle provision`` sets ``edge.ingest_keys``). An attacker's session connected to the
router *before* the ingest service did, so a queryable it declares is the one Zenoh routes to
first (as after an ingest restart).

:meth:`Site.snapshot` records every stored object's sha256 and every catalog row, so a test can
prove that an attack changed nothing it was not allowed to; :meth:`Site.assert_alive` proves a
legitimate vehicle can still upload and commit a small valid log.
"""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from edge_agent.ingest_client import IngestClient
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState
from edge_agent.uploader import StepResult, Uploader
from ingest.service import IngestService
from shared.catalog import Catalog, open_catalog
from shared.config import ZenohSettings
from shared.protocol import Signer, generate_keypair
from shared.store import ObjectStore, log_key, open_store
from shared.transport import (
    ingest_chunk_key,
    ingest_commit_key,
    ingest_status_key,
    open_router,
    open_session,
    wait_until_served,
)
from shared.transport.router import Router
from tests.ingest.conftest import free_endpoint, ingest_settings
from tests.ingest.logs import write_drive_log

VEHICLES = ("car-a", "car-b")
EDGE_CHUNK = 64 * 1024  # a 1 s log is a few chunks
REQUEST_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Snapshot:
    """What the site stores: object sha256 by key, catalog log rows and labelling jobs."""

    objects: dict[str, str]
    logs: frozenset[tuple[str, str, str, str]]  # vehicle, log, state, object key
    jobs: frozenset[tuple[str, str]]  # vehicle, log


@dataclass(frozen=True)
class Allowed:
    """What an attack may add: these store keys, and catalog rows (and jobs) for these logs."""

    objects: frozenset[str] = frozenset()
    logs: frozenset[tuple[str, str]] = frozenset()  # vehicle, log

    @classmethod
    def nothing(cls) -> Allowed:
        return cls()


@dataclass
class Vehicle:
    """A legitimate vehicle: the edge agent's spool, ingest client and uploader."""

    name: str
    spool: Spool
    client: IngestClient
    uploader: Uploader

    def upload(self, path: Path, log: str) -> tuple[StepResult, SpoolLogState]:
        """Spool ``path`` as ``log`` and run one uploader step on it."""
        self.spool.add_file(path, log=log)
        result = self.uploader.step()
        return result, self.spool.state(log)


class Site:
    """The running site; ``close()`` stops everything in reverse order."""

    def __init__(self, root: Path) -> None:
        self.root = root
        (root / "logs").mkdir(parents=True, exist_ok=True)
        self._opened: list[Any] = []
        self._logs = itertools.count()
        self.keys: dict[str, bytes] = {}
        self.vehicles: dict[str, Vehicle] = {}
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    def _start(self) -> None:
        self.endpoint = free_endpoint()
        self.router: Router = self._open(open_router(ZenohSettings(listen=[self.endpoint])))
        client = ZenohSettings(mode="client", connect=[self.endpoint])
        # Connected first (see the module doc); it declares nothing until an attack does.
        self.rogue: zenoh.Session = self._open(open_session(client))
        self.settings = ingest_settings(self.root)
        self.catalog: Catalog = self._open(open_catalog(self.settings.catalog))
        self.store: ObjectStore = self._open(open_store(self.settings.store))
        ingest_session = self._open(open_session(client))
        self.service = IngestService(self.settings, self.store, self.catalog)
        self.service.start(ingest_session)
        self._opened.append(self.service)
        self.session: zenoh.Session = self._open(open_session(client))  # the vehicles'
        reply_key = self.service.replies.signer
        self.ingest_keys = {reply_key.kid: reply_key.public_key}  # as provisioning gives them
        for name in VEHICLES:
            private, public = generate_keypair()
            self.catalog.add_vehicle(name, public)
            self.keys[name] = private
            signer = Signer(name, private, ingest_keys=self.ingest_keys)
            ingest = IngestClient(self.session, signer, REQUEST_TIMEOUT_S)
            spool = Spool(self.root / "edge" / name, name, EDGE_CHUNK)
            uploader = self._open(Uploader(spool, ingest))
            self.vehicles[name] = Vehicle(name, spool, ingest, uploader)
        for key in (
            ingest_status_key("car-a", "probe"),
            ingest_commit_key("car-a", "probe"),
            ingest_chunk_key("car-a", "probe", 0),
        ):
            if not wait_until_served(self.session, key):
                raise AssertionError(f"the ingest service never served {key}")
        for name in VEHICLES:  # something stored before the attacks, to stay intact
            self.assert_alive(name)

    def _open(self, thing: Any) -> Any:
        self._opened.append(thing)
        return thing

    def close(self) -> None:
        for thing in reversed(self._opened):
            thing.close()
        self._opened.clear()

    # --- what is stored -----------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        objects = {
            key: hashlib.sha256(self.store.get_bytes(key)).hexdigest()
            for key in self.store.list_keys()
        }
        logs = frozenset(
            (r.vehicle_id, r.log_id, r.state.value, r.object_key) for r in self.catalog.list_logs()
        )
        jobs = frozenset((j.vehicle_id, j.log_id) for j in self.catalog.list_jobs())
        return Snapshot(objects, logs, jobs)

    def assert_intact(self, before: Snapshot, after: Snapshot, allowed: Allowed) -> None:
        """Every object stored before is unchanged; nothing but ``allowed`` was added."""
        changed = {k for k in before.objects if after.objects.get(k) != before.objects[k]}
        assert not changed, f"stored objects changed or vanished: {sorted(changed)}"
        added = set(after.objects) - set(before.objects)
        assert added <= allowed.objects, f"unexpected objects: {sorted(added - allowed.objects)}"
        assert before.logs <= after.logs, f"catalog rows changed: {before.logs - after.logs}"
        new_logs = {(v, log) for v, log, _, _ in after.logs - before.logs}
        assert new_logs <= allowed.logs, f"unexpected catalog rows: {new_logs - allowed.logs}"
        new_jobs = after.jobs - before.jobs
        assert new_jobs <= allowed.logs, f"unexpected labelling jobs: {new_jobs - allowed.logs}"

    # --- liveness -----------------------------------------------------------------------
    def new_log(self, prefix: str = "alive") -> tuple[str, Path]:
        """A fresh valid 1 s drive log (its own content) and a log id for it."""
        n = next(self._logs)
        path = write_drive_log(self.root / "logs" / f"{prefix}-{n}.mcap", seconds=1.0, seed=n)
        return f"{prefix}-{n}", path

    @contextmanager
    def reconnected(self, name: str) -> Iterator[Vehicle]:
        """Vehicle ``name`` on a session of its own, opened now (as after a reconnect)."""
        with open_session(ZenohSettings(mode="client", connect=[self.endpoint])) as session:
            signer = Signer(name, self.keys[name], ingest_keys=self.ingest_keys)
            ingest = IngestClient(session, signer, REQUEST_TIMEOUT_S)
            spool = self.vehicles[name].spool
            with Uploader(spool, ingest) as uploader:
                yield Vehicle(name, spool, ingest, uploader)

    def assert_alive(self, vehicle: str = "car-a", *, via: Vehicle | None = None) -> Allowed:
        """A legitimate vehicle (``via``: this one) uploads and commits a small valid log,
        stored as sent; returns what that added."""
        before = self.snapshot()
        log, path = self.new_log()
        if via is not None:
            vehicle = via.name
            if not wait_until_served(via.client.session, ingest_status_key(vehicle, log)):
                raise AssertionError("the ingest service is not reachable from a new session")
        result, state = (via or self.vehicles[vehicle]).upload(path, log)
        assert (result.outcome, result.detail, state.state) == ("done", "committed", "committed")
        assert self.store.get_bytes(log_key(vehicle, log)) == path.read_bytes()
        record = self.catalog.get_log(vehicle, log)
        assert record is not None
        assert record.state.value == "stored"
        added = Allowed(frozenset({log_key(vehicle, log)}), frozenset({(vehicle, log)}))
        self.assert_intact(before, self.snapshot(), added)
        return added
