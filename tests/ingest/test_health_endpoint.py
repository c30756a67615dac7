"""``visc ingest``'s health endpoint, over real HTTP, from a real ingest process."""

from __future__ import annotations

import json
from pathlib import Path

from tests.ingest.conftest import free_endpoint
from tests.ingest.process import IngestProcess, visc
from tests.servers.health import get, served_port


def test_visc_ingest_serves_healthz_readyz_and_metrics_and_turns_unready_without_its_catalog(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    endpoint = free_endpoint()
    ingest = IngestProcess(data, endpoint)
    ingest.args = [a for a in ingest.args if a != "--no-metrics"]
    ingest.args[ingest.args.index("--mode") : ingest.args.index("--mode") + 4] = []
    ingest.args += ["--router", "--listen", endpoint, "--metrics-port", "0"]
    try:
        ingest.start()
        port = served_port(ingest.output())
        assert get(port, "/healthz") == (200, "text/plain; charset=utf-8", "ok\n")
        status, _, body = get(port, "/readyz")
        assert status == 200, body
        assert json.loads(body) == {
            "ready": True,
            "checks": ["catalog", "queryables", "store", "zenoh"],
        }
        status, _, body = get(port, "/metrics")
        assert status == 200
        assert "visc_ingest_open_uploads 0.0" in body
        assert get(port, "/")[0] == 404
        assert get(port, "/anything/else")[0] == 404
        for suffix in ("", "-wal", "-shm"):  # the catalog file goes away under the service
            (data / f"catalog.sqlite{suffix}").unlink(missing_ok=True)
        status, _, body = get(port, "/readyz")
        assert status == 503
        doc = json.loads(body)
        assert list(doc["failed"]) == ["catalog"]
        assert "catalog.sqlite is gone" in doc["failed"]["catalog"]
        assert get(port, "/healthz")[0] == 200
        assert ingest.terminate() == 0
    finally:
        ingest.kill()


def test_an_address_the_host_lacks_stops_visc_ingest_with_exit_code_5(tmp_path: Path) -> None:
    done = visc(tmp_path / "data", "ingest", "--router", "--listen", free_endpoint(),
                "--metrics-port", "0", "--metrics-host", "192.0.2.1")  # fmt: skip
    assert done.returncode == 5, done.stderr
    assert "cannot serve health and metrics on 192.0.2.1:0" in done.stderr
