"""The edge's telemetry and liveliness through the production router config (TLS, ACL).

The router runs the shipped deploy/zenoh/router.json5 over TLS with a throw-away CA (the setup
of tests/shared/transport/test_acl.py); the edge side is the agent's own :class:`Telemetry` on
a vehicle's session. A vehicle's reports and presence reach the fleet watcher (the ingest
service's user: a subscriber for the reports, liveliness queries for presence); the same code
told to speak for another vehicle gets nothing through. Denials are silent, so each check sends
the denied message first and an allowed one after it on the same session, waits for the allowed
one, then checks the denied one never arrived.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from edge_agent.telemetry import Telemetry
from shared.transport.keys import fleet_key, fleet_selector
from tests.shared.transport.test_acl import WAIT_S, Fleet


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    fleet = Fleet(tmp_path_factory.mktemp("edge-acl"))
    try:
        yield fleet
    finally:
        fleet.close()


class Watch:
    """The telemetry documents the fleet watcher received."""

    def __init__(self) -> None:
        self.reports: list[tuple[str, dict[str, Any]]] = []
        self._cond = threading.Condition()

    def on_report(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.reports.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))
            self._cond.notify_all()

    def wait_report(self, key: str, marker: str, timeout_s: float = WAIT_S) -> bool:
        def seen() -> bool:
            return any(k == key and d.get("marker") == marker for k, d in self.reports)

        with self._cond:
            return self._cond.wait_for(seen, timeout_s)


@pytest.fixture
def watch(fleet: Fleet) -> Iterator[Watch]:
    watcher = fleet.sessions["ingest"]
    watch = Watch()
    reports = watcher.declare_subscriber(fleet_selector("telemetry"), watch.on_report)
    try:
        yield watch
    finally:
        reports.undeclare()


def telemetry(session: zenoh.Session, vehicle: str, marker: list[str]) -> Telemetry:
    """The agent's Telemetry, its report carrying ``marker[0]`` to tell the sends apart."""
    return Telemetry(session, vehicle, lambda: {"marker": marker[0]})


def warm_up(own: Telemetry, marker: list[str], watch: Watch) -> None:
    """Report until the watcher gets one: its subscription has reached the router."""
    marker[0] = "warm-up"
    for _ in range(100):
        own.step()
        if watch.wait_report(own.telemetry_key, "warm-up", timeout_s=0.1):
            return
    raise AssertionError(f"the watcher never received {own.telemetry_key}")


def alive(fleet: Fleet) -> set[str]:
    """The liveliness tokens under the fleet's alive keys, as the watcher's query finds them."""
    replies = fleet.sessions["ingest"].liveliness().get(fleet_selector("alive"), timeout=2)
    return {str(r.ok.key_expr) for r in replies if r.ok is not None}


def until_alive(fleet: Fleet, present: str | None = None, gone: str | None = None) -> set[str]:
    """Query the tokens until ``present`` is among them and ``gone`` is not (a query can miss
    a change the router has only just routed); the last answer."""
    found: set[str] = set()
    for _ in range(50):
        found = alive(fleet)
        if (present is None or present in found) and (gone is None or gone not in found):
            break
    return found


def test_a_vehicles_presence_and_telemetry_reach_the_fleet_watcher(
    fleet: Fleet, watch: Watch
) -> None:
    marker = ["first"]
    own = telemetry(fleet.sessions["veh-0001"], "veh-0001", marker)
    own.start()
    try:
        assert fleet_key("veh-0001", "alive") in until_alive(fleet, present=own.alive_key)
        warm_up(own, marker, watch)
        marker[0] = "first"
        assert own.step().outcome == "sent"
        assert watch.wait_report(fleet_key("veh-0001", "telemetry"), "first")
        (_, doc) = next(r for r in watch.reports if r[1]["marker"] == "first")
        assert doc["vehicle"] == "veh-0001"
        assert doc["v"] == 1
    finally:
        own.close()
    # the token withdrawn on close: the watcher sees the vehicle leave
    assert fleet_key("veh-0001", "alive") not in until_alive(fleet, gone=own.alive_key)


def test_a_vehicle_cannot_report_or_be_present_as_another_vehicle(
    fleet: Fleet, watch: Watch
) -> None:
    session = fleet.sessions["veh-0001"]
    marker = ["forged"]
    forged = telemetry(session, "veh-0002", marker)  # veh-0001's credentials, veh-0002's keys
    own = telemetry(session, "veh-0001", marker)
    forged.start()
    own.start()
    try:
        warm_up(own, marker, watch)
        marker[0] = "forged"
        forged.step()  # Zenoh drops it at the router: the put itself raises nothing
        marker[0] = "after"
        own.step()  # same link, after the forged one
        assert watch.wait_report(fleet_key("veh-0001", "telemetry"), "after")
        assert all(key != fleet_key("veh-0002", "telemetry") for key, _ in watch.reports)
        # asked until veh-0001's own token (declared after the forged one) shows
        tokens = until_alive(fleet, present=own.alive_key)
        assert fleet_key("veh-0001", "alive") in tokens
        assert fleet_key("veh-0002", "alive") not in tokens
    finally:
        own.close()
        forged.close()


def test_the_real_vehicle_still_reports_under_its_own_keys(fleet: Fleet, watch: Watch) -> None:
    marker = ["own"]
    other = telemetry(fleet.sessions["veh-0002"], "veh-0002", marker)
    other.start()
    try:
        assert fleet_key("veh-0002", "alive") in until_alive(fleet, present=other.alive_key)
        warm_up(other, marker, watch)
        marker[0] = "own"
        other.step()
        assert watch.wait_report(fleet_key("veh-0002", "telemetry"), "own")
    finally:
        other.close()
