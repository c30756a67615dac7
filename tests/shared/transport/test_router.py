"""The router: in-process, as the ``visc router`` command, and killed and restarted under load."""

from __future__ import annotations

import json
import resource
import signal
import threading
from pathlib import Path

import pytest

from shared.config import ZenohSettings
from shared.retry import RetryPolicy
from shared.transport.errors import RequestTimeoutError, TransportUnavailableError
from shared.transport.router import (
    DEFAULT_LISTEN,
    Router,
    open_files_wanted,
    open_router,
    raise_open_files,
    router_config,
    run_router,
)
from shared.transport.rpc import request, serve, wait_until_served
from shared.transport.session import open_session
from tests.shared.transport.conftest import RouterProcess, client_settings, free_endpoint
from tests.shared.transport.flood import ADMITTED_WITHIN_MS, Flood, ensure_open_files, port_of
from tests.system_parts import part_missing


def test_router_listens_on_loopback_7447_by_default() -> None:
    _, endpoints = router_config(ZenohSettings())
    assert endpoints == [DEFAULT_LISTEN] == ["tcp/127.0.0.1:7447"]


def test_router_listen_comes_from_settings_then_the_config_file(tmp_path: Path) -> None:
    path = tmp_path / "router.json5"
    path.write_text("{ listen: { endpoints: ['tcp/127.0.0.1:17447'] } }")
    from_file = ZenohSettings(config_file=path)
    assert router_config(from_file)[1] == ["tcp/127.0.0.1:17447"]
    both = ZenohSettings(config_file=path, listen=["tcp/127.0.0.1:27447"])
    config, endpoints = router_config(both)
    assert endpoints == ["tcp/127.0.0.1:27447"]
    assert json.loads(config.get_json("mode")) == "router"


def test_run_router_serves_until_its_stop_event_is_set() -> None:
    endpoint = free_endpoint()
    stop = threading.Event()
    ready: list[list[str]] = []
    started = threading.Event()

    def on_ready(router: Router) -> None:
        ready.append(router.endpoints)
        started.set()

    settings = ZenohSettings(listen=[endpoint])
    thread = threading.Thread(target=run_router, args=(settings, stop, on_ready))
    thread.start()
    try:
        assert started.wait(20)
        with open_session(client_settings(endpoint)) as session:
            assert len(session.info.routers_zid()) == 1
    finally:
        stop.set()
        thread.join(20)
    assert not thread.is_alive()
    assert ready == [[endpoint]]


def test_a_second_router_on_a_taken_port_is_unavailable_naming_it() -> None:
    endpoint = free_endpoint()
    with (
        open_router(ZenohSettings(listen=[endpoint])),
        pytest.raises(TransportUnavailableError, match=endpoint),
    ):
        open_router(ZenohSettings(listen=[endpoint]))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_visc_router_logs_its_start_and_exits_cleanly_on_a_signal(
    router_process: RouterProcess, signum: signal.Signals
) -> None:
    line = router_process.start()
    assert f"router_started endpoints={router_process.endpoint}" in line
    with open_session(client_settings(router_process.endpoint)) as session:
        assert len(session.info.routers_zid()) == 1
    assert router_process.signal(signum) == 0
    assert f"router_stopped signal={signum.name}" in router_process.output()


def test_requests_succeed_again_after_the_router_is_killed_and_restarted(
    router_process: RouterProcess,
) -> None:
    router_process.start()
    settings = client_settings(router_process.endpoint)
    key = "test/restart/echo"
    with (
        open_session(settings) as server,
        open_session(settings) as client,
        serve(server, key, lambda _k, payload, _a: payload),
    ):
        assert wait_until_served(client, key)
        assert request(client, key, b"before").payload == b"before"

        router_process.stop()  # SIGKILL: no goodbye to the sessions
        with pytest.raises(RequestTimeoutError):
            request(client, key, b"while down", timeout_s=1.0)

        router_process.start()  # same port; both sessions reconnect on their own
        policy = RetryPolicy(initial_s=0.1, multiplier=1.5, max_delay_s=1.0, max_time_s=30)
        reply = request(
            client,
            key,
            b"after",
            timeout_s=2.0,
            policy=policy,
        )
        assert reply.payload == b"after"


def test_visc_router_started_at_1024_open_files_admits_a_vehicle_under_1100_idle_connections(
    tmp_path: Path,
) -> None:
    """At a common soft limit of 1024, 1100 idle connections leave the router no descriptor to
    accept the vehicle with until the first of them time out; it raises the limit to cover its
    bounds. The vehicle gives up before any could time out (ADMITTED_WITHIN_MS)."""
    hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
    wanted = open_files_wanted(router_config(ZenohSettings())[0])
    if hard != resource.RLIM_INFINITY and hard < wanted:
        part_missing(f"the hard open-file limit ({hard}) is below what the router wants")
    ensure_open_files(1100 + 512)  # this process's end of the flood
    router = RouterProcess(free_endpoint(), tmp_path, open_files=1024)
    try:
        assert f"open_files={wanted}" in router.start()
        settings = client_settings(router.endpoint)
        key = "test/fd/echo"
        with (
            open_session(settings) as server,
            serve(server, key, lambda _k, payload, _a: payload),
            Flood(port_of(router.endpoint), 1100) as flood,
        ):
            flood.refill()
            with open_session(settings, overrides=ADMITTED_WITHIN_MS) as vehicle:
                assert wait_until_served(vehicle, key)
                assert request(vehicle, key, b"ping").payload == b"ping"
    finally:
        router.stop()


def test_visc_router_warns_when_the_hard_open_file_limit_is_below_its_bounds(
    tmp_path: Path,
) -> None:
    router = RouterProcess(free_endpoint(), tmp_path, open_files=512, hard_open_files=512)
    try:
        assert "open_files=512" in router.start()
        assert "router_open_files_low open_files=512 wanted=3304" in "".join(router.lines)
    finally:
        router.stop()


def test_raise_open_files_never_lowers_the_limit_nor_passes_the_hard_one() -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    assert raise_open_files(16) == soft
    if hard != resource.RLIM_INFINITY:
        assert raise_open_files(hard + 1000) == hard
