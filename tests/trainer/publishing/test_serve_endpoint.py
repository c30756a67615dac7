"""``visc model serve``'s health endpoint, over real HTTP, from a real model server."""

from __future__ import annotations

import json
from pathlib import Path

from tests.servers.health import get, served_port
from tests.servers.visc import Process


def test_visc_model_serve_answers_healthz_readyz_and_metrics(tmp_path: Path) -> None:
    server = Process("model-server", tmp_path / "data", ["model", "serve", "--metrics-port", "0"])
    try:
        server.start("model_server_started")
        port = served_port(server.output())
        assert get(port, "/healthz") == (200, "text/plain; charset=utf-8", "ok\n")
        status, _, body = get(port, "/readyz")
        assert status == 200, body
        assert json.loads(body)["checks"] == ["catalog", "queryables", "store", "zenoh"]
        status, _, text = get(port, "/metrics")
        assert status == 200
        assert "visc_model_server_request_errors_total 0.0" in text
        assert "visc_model_server_announcements_total 0.0" in text
        assert get(port, "/models")[0] == 404
        assert server.terminate() == 0
        assert "model_server_stopped" in server.output()
    finally:
        server.kill()


def test_visc_model_serve_has_no_endpoint_by_default(tmp_path: Path) -> None:
    server = Process("model-server", tmp_path / "data", ["model", "serve"])
    try:
        server.start("model_server_started")
        assert "metrics_serving" not in server.output()
        assert server.terminate() == 0
    finally:
        server.kill()
