"""The walkthrough's generator (deploy/compose/make-secrets.sh, which runs `visc router
credentials`, `visc ingest keygen` and `visc model keygen`) makes files that work.

It runs the script as deploy/README.md says, into a folder laid out as /etc/visc, then starts a
real `visc router` process on the generated router.json5 (TLS, users, ACL) and connects the
generated client configs of a vehicle and of the ingest service: the vehicle is served under its
own id only, and a wrong password is refused. Every file compose.yaml and create-secrets.sh name
is among what the script made, so the doc, the script and the deploy files cannot drift apart.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared.config import ZenohSettings
from shared.transport.errors import RequestTimeoutError, TransportUnavailableError
from shared.transport.keys import INGEST_CHUNK_SELECTOR, ingest_chunk_key
from shared.transport.rpc import request, serve, wait_until_served
from shared.transport.session import open_session
from tests.deploy.deployfiles import DEPLOY, K8S, ROOT, compose
from tests.shared.transport.conftest import RouterProcess, free_port
from tests.system_parts import part_missing
from visc.cli import main

SCRIPT = DEPLOY / "compose" / "make-secrets.sh"
VISC = Path(sys.executable).parent / "visc"


def make_secrets(out: Path, vehicles: str) -> None:
    if shutil.which("openssl") is None:
        part_missing("openssl is not installed (make-secrets.sh makes the TLS files with it)")
    env = {**os.environ, "VEHICLES": vehicles, "PUBLIC_HOST": "localhost", "VISC_ETC": str(out)}
    env.update(VISC=str(VISC), VISC_DATA_DIR=str(out / "data"))
    env.pop("VISC_CONFIG", None)
    subprocess.run(["bash", str(SCRIPT), str(out)], env=env, check=True, cwd=ROOT,
                   capture_output=True, timeout=120)  # fmt: skip


@pytest.fixture(scope="module")
def secrets_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("etc-visc")
    make_secrets(out, "veh-0001 veh-0002")
    return out


@pytest.fixture(scope="module")
def router(secrets_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    endpoint = f"tls/localhost:{free_port()}"
    config = str(secrets_dir / "zenoh" / "router.json5")
    process = RouterProcess(endpoint, tmp_path_factory.mktemp("router"), "--zenoh-config", config)
    try:
        process.start()
        yield endpoint
    finally:
        process.stop()


def client(
    secrets_dir: Path, who: str, endpoint: str, password: str | None = None
) -> ZenohSettings:
    """The generated client config of ``who``, aimed at the test router's port."""
    settings = ZenohSettings(
        mode="client",
        connect=[endpoint],
        config_file=secrets_dir / "zenoh" / "clients" / f"{who}.json5",
    )
    if password is not None:
        settings.user, settings.password = who, password  # type: ignore[assignment]
    return settings


def test_every_file_compose_and_kubernetes_mount_is_made(secrets_dir: Path) -> None:
    for name, secret in compose()["secrets"].items():
        assert (secrets_dir / secret["file"].removeprefix("./secrets/")).is_file(), name
    script = (K8S / "create-secrets.sh").read_text()
    for ref in re.findall(r'"\$(dir|z)/([^"]+)"', script):
        base = secrets_dir if ref[0] == "dir" else secrets_dir / "zenoh"
        assert (base / ref[1]).is_file(), ref


def test_the_router_certificate_names_every_host_clients_connect_to(secrets_dir: Path) -> None:
    from cryptography import x509

    from tests.deploy.test_commands import COMMANDS

    cert = x509.load_pem_x509_certificate((secrets_dir / "zenoh/tls/router.crt").read_bytes())
    names = set(
        cert.extensions.get_extension_for_class(
            x509.SubjectAlternativeName
        ).value.get_values_for_type(x509.DNSName)
    )
    hosts = {"localhost"}  # PUBLIC_HOST here: the vehicles' client configs
    for _where, _argv, env in COMMANDS:
        for endpoint in json.loads(env.get("VISC_ZENOH__CONNECT", "[]")):
            hosts.add(endpoint.removeprefix("tls/").rsplit(":", 1)[0])
    assert hosts - {"localhost"}, "no service connects to the router"
    assert hosts <= names


def test_secret_files_are_private(secrets_dir: Path) -> None:
    private = [secrets_dir / "visc.toml", secrets_dir / "ingest.key", secrets_dir / "model.key"]
    private += [p for p in (secrets_dir / "zenoh").rglob("*") if p.is_file()]
    private += [secrets_dir / "zenoh" / "tls" / "router.key"]
    for path in private:
        assert stat.S_IMODE(path.stat().st_mode) & 0o077 == 0, path


def test_a_vehicle_is_served_under_its_own_id_only(secrets_dir: Path, router: str) -> None:
    log = f"log-{uuid.uuid4().hex[:12]}"
    with (
        open_session(client(secrets_dir, "ingest", router)) as ingest,
        open_session(client(secrets_dir, "veh-0001", router)) as vehicle,
        serve(ingest, INGEST_CHUNK_SELECTOR, lambda _k, payload, _a: payload),
    ):
        own = ingest_chunk_key("veh-0001", log, 0)
        assert wait_until_served(vehicle, own)
        assert request(vehicle, own, b"chunk").payload == b"chunk"
        with pytest.raises(RequestTimeoutError):
            request(vehicle, ingest_chunk_key("veh-0002", log, 0), b"forged", timeout_s=2.0)


def test_a_wrong_password_is_refused(secrets_dir: Path, router: str) -> None:
    with pytest.raises(TransportUnavailableError):
        open_session(client(secrets_dir, "veh-0002", router, password="not-its-password")).close()


def test_adding_a_vehicle_keeps_every_other_password(secrets_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "etc-visc"
    shutil.copytree(secrets_dir, out)
    before = dict(line.split(":", 1) for line in (out / "zenoh" / "users.txt").read_text().split())
    make_secrets(out, "veh-0001 veh-0002 veh-0003")
    after = dict(line.split(":", 1) for line in (out / "zenoh" / "users.txt").read_text().split())
    assert set(after) == set(before) | {"veh-0003"}
    assert {k: after[k] for k in before} == before
    assert '"vehicle-veh-0003"' in (out / "zenoh" / "router.json5").read_text()
    assert (out / "ingest.key").read_bytes() == (secrets_dir / "ingest.key").read_bytes()


def readme_commands(prefix: str) -> list[str]:
    """The shell lines of deploy/README.md's code blocks that start with ``prefix``."""
    text = (DEPLOY / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.S)
    lines = [
        re.sub(r"\s+#.*$", "", line) for b in blocks for line in b.replace("\\\n", " ").splitlines()
    ]
    return [" ".join(line.split()) for line in lines if line.startswith(prefix)]


def test_the_readmes_credentials_command_runs_as_written(tmp_path: Path) -> None:
    (command,) = readme_commands("visc router credentials")
    argv = shlex.split(command.replace("/etc/visc/zenoh", str(tmp_path)))
    assert main(argv[1:]) == 0
    users = (tmp_path / "users.txt").read_text()
    assert users.startswith("veh-0001:")
    assert (tmp_path / "clients" / "trainer.json5").is_file()


def test_the_readmes_make_secrets_line_sets_what_the_script_reads() -> None:
    lines = readme_commands("VEHICLES=")
    assert lines
    script = SCRIPT.read_text()
    for line in lines:
        assert "deploy/compose/make-secrets.sh" in line
        for name in re.findall(r"(\w+)=", line.split("deploy/")[0]):
            assert f"${{{name}:-" in script, name
