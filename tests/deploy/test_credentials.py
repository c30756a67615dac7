"""`visc router credentials`: the users file, ACL, router config and client configs it writes."""

from __future__ import annotations

import json
import stat
from pathlib import Path
from typing import Any

import pytest
import zenoh

from shared.config import MiB
from shared.transport.acl import fleet_access_control
from tests.deploy.deployfiles import DEPLOY
from visc.cli import main
from visc.commands.router import ROUTER_TEMPLATE

CLIENT_JSON5 = DEPLOY / "zenoh" / "client.json5"


def credentials(out: Path, *args: str) -> int:
    return main(["router", "credentials", "--out", str(out), *args])


def users(out: Path) -> dict[str, str]:
    return dict(line.split(":", 1) for line in (out / "users.txt").read_text().splitlines())


def config_json(path: Path, key: str) -> Any:
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


def test_it_writes_every_file_private_with_a_password_per_identity(tmp_path: Path) -> None:
    assert credentials(tmp_path, "--vehicle", "veh-0001", "--vehicle", "veh-0002") == 0
    made = users(tmp_path)
    assert list(made) == ["veh-0001", "veh-0002", "ingest", "trainer"]
    assert len(set(made.values())) == 4
    assert all(len(p) >= 40 for p in made.values())  # 32 random bytes, URL-safe base64
    files = ["users.txt", "access_control.json", "router.json5"]
    files += [f"clients/{who}.json5" for who in made]
    for name in files:
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o600, name
    acl = json.loads((tmp_path / "access_control.json").read_text())
    assert acl == fleet_access_control(["veh-0001", "veh-0002"])


def test_the_router_config_is_the_template_with_the_fleets_acl_and_paths(tmp_path: Path) -> None:
    tls = tmp_path / "tls"
    args = ["--vehicle", "veh-0007", "--tls-dir", str(tls), "--users-path", str(tmp_path / "u")]
    assert credentials(tmp_path, *args) == 0
    router = tmp_path / "router.json5"
    subject = config_json(router, "access_control")["subjects"][0]
    assert {k: v for k, v in subject.items() if v is not None} == {
        "id": "vehicle-veh-0007",
        "usernames": ["veh-0007"],
    }
    assert config_json(router, "transport/auth/usrpwd/dictionary_file") == str(tmp_path / "u")
    assert config_json(router, "transport/link/tls/listen_certificate") == str(tls / "router.crt")
    assert config_json(router, "transport/link/tls/root_ca_certificate") == str(tls / "ca.crt")
    for key in ("listen", "transport/unicast", "transport/link/protocols", "scouting"):
        assert config_json(router, key) == config_json(ROUTER_TEMPLATE, key), key


def test_a_client_config_is_the_shipped_example_with_its_own_credentials(tmp_path: Path) -> None:
    assert credentials(tmp_path, "--vehicle", "veh-0001", "--endpoint", "tls/r.example:7447") == 0
    generated = tmp_path / "clients" / "veh-0001.json5"
    for key in ("mode", "scouting", "transport/link/tls/root_ca_certificate"):
        assert config_json(generated, key) == config_json(CLIENT_JSON5, key), key
    assert config_json(generated, "connect/endpoints") == ["tls/r.example:7447"]
    assert config_json(generated, "transport/auth/usrpwd/user") == "veh-0001"
    password = config_json(generated, "transport/auth/usrpwd/password")
    assert password == users(tmp_path)["veh-0001"]


def test_a_second_run_keeps_passwords_drops_retired_vehicles_and_rotate_renews(
    tmp_path: Path,
) -> None:
    assert credentials(tmp_path, "--vehicle", "veh-0001", "--vehicle", "veh-0002") == 0
    first = users(tmp_path)
    assert credentials(tmp_path, "--vehicle", "veh-0002", "--vehicle", "veh-0003") == 0
    second = users(tmp_path)
    assert "veh-0001" not in second
    assert not (tmp_path / "clients" / "veh-0001.json5").exists()
    assert (tmp_path / "clients" / "veh-0003.json5").exists()
    assert not (tmp_path / "access_control.json").read_text().count('"veh-0001"')
    assert {k: second[k] for k in ("veh-0002", "ingest", "trainer")} == {
        k: first[k] for k in ("veh-0002", "ingest", "trainer")
    }
    assert credentials(tmp_path, "--vehicle", "veh-0002", "--rotate") == 0
    assert not set(users(tmp_path).values()) & set(second.values())


def test_a_vehicles_file_lists_ids_with_comments(tmp_path: Path) -> None:
    listed = tmp_path / "vehicles.txt"
    listed.write_text("# the fleet\nveh-0001\n\nveh-0002  # bench car\n")
    assert credentials(tmp_path / "out", "--vehicles-file", str(listed)) == 0
    assert list(users(tmp_path / "out"))[:2] == ["veh-0001", "veh-0002"]


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["--vehicle", "veh 1"], 3),
        (["--vehicle", "ingest"], 2),
        (["--vehicle", "veh-1", "--vehicle", "veh-1"], 2),
        (["--vehicle", "veh-1", "--vehicles-file", "/nonexistent/vehicles.txt"], 4),
    ],
    ids=["invalid-id", "vehicle-named-like-a-service", "twice", "missing-vehicles-file"],
)
def test_bad_input_is_refused_and_nothing_is_written(
    tmp_path: Path, args: list[str], code: int, capsys: pytest.CaptureFixture[str]
) -> None:
    assert credentials(tmp_path / "out", *args) == code
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "out" / "users.txt").exists()


def test_an_oversized_or_malformed_users_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "users.txt").write_text("veh-0001 no colon\n")
    assert credentials(tmp_path, "--vehicle", "veh-0001") == 3
    (tmp_path / "users.txt").write_bytes(b"a:b\n" * (MiB + 1))
    assert credentials(tmp_path, "--vehicle", "veh-0001") == 3


def test_a_template_without_the_acl_section_is_refused(tmp_path: Path) -> None:
    template = tmp_path / "router.json5"
    template.write_text('{ mode: "router" }\n')
    args = ["--vehicle", "veh-0001", "--router-template", str(template)]
    assert credentials(tmp_path / "out", *args) == 3
