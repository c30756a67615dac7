"""``visc vehicle`` (operator provisioning) and ``visc ingest`` with an embedded router."""

from __future__ import annotations

import json
import re
import stat
import urllib.request
from pathlib import Path

from shared.catalog import open_catalog
from shared.config import CatalogSettings, ZenohSettings
from shared.protocol import (
    Signer,
    generate_keypair,
    load_private_key,
    public_key_of,
    trusted_reply_keys,
)
from shared.releases import parse_public_key
from shared.transport import ingest_commit_key, open_session, wait_until_served
from tests.ingest.client import Uploader
from tests.ingest.conftest import free_endpoint
from tests.ingest.process import IngestProcess, visc


def catalog_url(data_dir: Path) -> str:
    return f"sqlite:///{data_dir / 'catalog.sqlite'}"


def test_vehicle_add_writes_a_private_key_and_registers_its_public_half(tmp_path: Path) -> None:
    data = tmp_path / "data"
    key = tmp_path / "keys" / "car-a.key"
    done = visc(data, "vehicle", "add", "car-a", "--key-out", str(key), "--description", "test")
    assert done.returncode == 0, done.stderr
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    public = public_key_of(load_private_key(key))
    assert public.hex() in done.stdout
    with open_catalog(CatalogSettings(url=catalog_url(data))) as catalog:
        vehicle = catalog.get_vehicle("car-a")
    assert vehicle is not None
    assert (vehicle.public_key_bytes, vehicle.description) == (public, "test")
    again = visc(data, "vehicle", "add", "car-a", "--key-out", str(key))
    assert again.returncode == 2
    assert "exists" in again.stderr


def test_vehicle_add_registers_an_existing_public_key_and_list_and_disable_work(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    _, public = generate_keypair()
    assert visc(data, "vehicle", "add", "car-b", "--public-key", public.hex()).returncode == 0
    other = generate_keypair()[1].hex()
    clash = visc(data, "vehicle", "add", "car-b", "--public-key", other)
    assert clash.returncode == 6  # refused: another key for a registered vehicle
    assert visc(data, "vehicle", "disable", "car-b").returncode == 0
    listed = visc(data, "vehicle", "list", "--json")
    assert [json.loads(line) for line in listed.stdout.splitlines()] == [
        {
            "vehicle_id": "car-b",
            "public_key": public.hex(),
            "disabled": True,
            "uploads": True,
            "description": "",
        }
    ]
    assert visc(data, "vehicle", "enable", "car-b").returncode == 0
    assert "enabled" in visc(data, "vehicle", "list").stdout
    assert visc(data, "vehicle", "disable", "car-zz").returncode == 4


def test_ingest_keygen_writes_a_private_key_and_its_public_half(tmp_path: Path) -> None:
    key = tmp_path / "keys" / "ingest.key"
    done = visc(tmp_path / "data", "ingest", "keygen", "--out", str(key))
    assert done.returncode == 0, done.stderr
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    public = parse_public_key(str(key.with_name("ingest.key.pub")))
    assert public == public_key_of(load_private_key(key))
    again = visc(tmp_path / "data", "ingest", "keygen", "--out", str(key))
    assert again.returncode == 2
    assert "exists" in again.stderr


def test_visc_ingest_refuses_to_start_without_the_configured_reply_key(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "ingest.key"
    done = visc(tmp_path / "data", "ingest", "--reply-key", str(missing), "--no-metrics")
    assert done.returncode == 2
    assert "ingest.reply_key" in done.stderr
    assert "visc ingest keygen" in done.stderr


def test_visc_ingest_with_an_embedded_router_serves_uploads_metrics_and_stops_on_sigterm(
    tmp_path: Path, good_log: Path
) -> None:
    data = tmp_path / "data"
    data.mkdir()
    key = tmp_path / "car-a.key"
    assert visc(data, "vehicle", "add", "car-a", "--key-out", str(key)).returncode == 0
    reply_key = tmp_path / "ingest.key"
    assert visc(data, "ingest", "keygen", "--out", str(reply_key)).returncode == 0
    trusted = trusted_reply_keys([parse_public_key(f"{reply_key}.pub")])
    endpoint = free_endpoint()
    ingest = IngestProcess(data, endpoint, "--reply-key", str(reply_key))
    ingest.args = [a for a in ingest.args if a != "--no-metrics"]
    ingest.args[ingest.args.index("--mode") : ingest.args.index("--mode") + 4] = []
    ingest.args += ["--router", "--listen", endpoint, "--metrics-port", "0"]
    try:
        ingest.start()
        port = int(re.findall(r"metrics_serving port=(\d+)", ingest.output())[0])
        with open_session(ZenohSettings(mode="client", connect=[endpoint])) as session:
            assert wait_until_served(session, ingest_commit_key("car-a", "probe"), 20)
            signer = Signer("car-a", load_private_key(key), ingest_keys=trusted)
            assert Uploader(session, signer).upload("log-1", good_log).state == "committed"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as page:
            text = page.read().decode()
        assert 'visc_ingest_logs_total{state="stored"} 1.0' in text
        assert f"visc_ingest_chunk_bytes_total {float(good_log.stat().st_size)}" in text
        assert "visc_ingest_request_seconds_bucket" in text
        assert ingest.terminate() == 0
        assert "ingest_stopped" in ingest.output()
    finally:
        ingest.kill()
