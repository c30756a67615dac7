"""Building Zenoh configs from settings and opening sessions against a real router."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

from shared.config import MiB, ZenohSettings
from shared.errors import UnavailableError
from shared.transport.errors import TransportConfigError, TransportUnavailableError
from shared.transport.session import BOUNDS, build_config, open_session, zenoh_message
from tests.shared.transport.conftest import client_settings, free_endpoint


def value(config: zenoh.Config, key: str) -> object:
    return json.loads(config.get_json(key))


def test_settings_become_mode_endpoints_and_no_scouting() -> None:
    settings = ZenohSettings(
        mode="client", connect=["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"], listen=[]
    )
    config = build_config(settings)
    assert value(config, "mode") == "client"
    assert value(config, "connect/endpoints") == ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"]
    assert value(config, "scouting/multicast/enabled") is False
    assert value(config, "scouting/gossip/enabled") is False


def test_scouting_on_leaves_zenoh_defaults() -> None:
    config = build_config(ZenohSettings(mode="peer", scouting=True))
    assert value(config, "scouting/multicast/enabled") is None  # zenoh's own default applies
    assert value(config, "scouting/gossip/enabled") is None


def test_config_file_is_loaded_first_and_settings_win(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{\n  // a comment, as JSON5 allows\n  mode: 'router',\n"
        "  connect: { endpoints: ['tcp/127.0.0.1:1'] },\n"
        "  transport: { link: { tx: { lease: 4321 } } },\n}\n"
    )
    settings = ZenohSettings(mode="client", connect=["tcp/127.0.0.1:2"], config_file=path)
    config = build_config(settings)
    assert value(config, "transport/link/tx/lease") == 4321  # from the file
    assert value(config, "mode") == "client"  # settings over the file
    assert value(config, "connect/endpoints") == ["tcp/127.0.0.1:2"]


def test_overrides_are_applied_last() -> None:
    config = build_config(
        client_settings("tcp/127.0.0.1:1"),
        overrides={"transport/auth/usrpwd/user": "veh-1", "connect/endpoints": ["tcp/[::1]:3"]},
    )
    assert value(config, "transport/auth/usrpwd/user") == "veh-1"
    assert value(config, "connect/endpoints") == ["tcp/[::1]:3"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("{ mode: 'client', nosuch: 1 }", "unknown field `nosuch`"),
        ("{ mode: ", "zenoh config file"),
    ],
)
def test_a_bad_config_file_is_a_config_error_naming_the_file(
    tmp_path: Path, text: str, expected: str
) -> None:
    path = tmp_path / "bad.json5"
    path.write_text(text)
    with pytest.raises(TransportConfigError, match=expected) as info:
        build_config(ZenohSettings(config_file=path))
    assert str(path) in str(info.value)
    assert ".rs:" not in str(info.value)  # the Rust source location is stripped


def test_a_missing_config_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(TransportConfigError, match=r"missing\.json5"):
        build_config(ZenohSettings(config_file=tmp_path / "missing.json5"))


@pytest.mark.parametrize(
    ("key", "bad"),
    [("connect/endpoints", ["nonsense"]), ("mode", "bogus"), ("no/such/key", 1)],
)
def test_values_zenoh_refuses_are_config_errors(key: str, bad: object) -> None:
    with pytest.raises(TransportConfigError, match=key.split("/")[0]):
        build_config(ZenohSettings(), overrides={key: bad})


def test_a_client_without_endpoints_or_scouting_is_refused() -> None:
    with pytest.raises(TransportConfigError, match="connect endpoints"):
        build_config(ZenohSettings(mode="client"))


def test_a_client_that_cannot_reach_its_router_is_unavailable_naming_the_endpoint() -> None:
    endpoint = free_endpoint()  # nothing listens there
    with pytest.raises(TransportUnavailableError, match=endpoint) as info:
        open_session(client_settings(endpoint))
    assert isinstance(info.value, UnavailableError)
    assert info.value.exit_code == 5
    assert isinstance(info.value.__cause__, zenoh.ZError)


def test_a_client_session_connects_to_the_router_and_closes(router_endpoint: str) -> None:
    with open_session(client_settings(router_endpoint)) as session:
        assert len(session.info.routers_zid()) == 1
    assert session.is_closed()


def test_zenoh_message_strips_the_rust_location() -> None:
    err = zenoh.ZError("Unable to connect!  at /root/.cargo/x/orchestrator.rs:447.")
    assert zenoh_message(err) == "Unable to connect!"


def test_credentials_and_tls_files_from_settings_reach_the_zenoh_config(tmp_path: Path) -> None:
    import json

    from shared.config import ZenohSettings
    from shared.transport.session import build_config

    settings = ZenohSettings(
        mode="client",
        connect=["tls/127.0.0.1:7447"],
        user="veh-0001",
        password="s3cret",  # type: ignore[arg-type]
        tls_root_ca=tmp_path / "ca.crt",
    )
    config = build_config(settings)
    assert json.loads(config.get_json("transport/auth/usrpwd/user")) == "veh-0001"
    assert json.loads(config.get_json("transport/auth/usrpwd/password")) == "s3cret"
    ca = json.loads(config.get_json("transport/link/tls/root_ca_certificate"))
    assert ca == str(tmp_path / "ca.crt")


def test_every_session_is_bounded_by_default() -> None:
    config = build_config(client_settings("tcp/127.0.0.1:1"))
    assert value(config, "transport/unicast/accept_timeout") == 5000
    assert value(config, "transport/unicast/accept_pending") == 2048
    assert value(config, "transport/unicast/max_sessions") == 1000
    assert value(config, "transport/link/rx/max_message_size") == 9 * MiB
    assert value(config, "transport/shared_memory/enabled") is False
    assert set(BOUNDS.values()) <= set(ZenohSettings.model_fields)


def test_a_bound_the_file_sets_is_kept_unless_the_settings_set_it(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{ transport: { unicast: { accept_pending: 300 }, link: { rx: { max_message_size: 4096"
        "000 } } } }"
    )
    from_file = build_config(ZenohSettings(config_file=path))
    assert value(from_file, "transport/unicast/accept_pending") == 300
    assert value(from_file, "transport/link/rx/max_message_size") == 4_096_000
    assert value(from_file, "transport/unicast/accept_timeout") == 5000  # the file is silent
    explicit = build_config(ZenohSettings(config_file=path, accept_pending=50))
    assert value(explicit, "transport/unicast/accept_pending") == 50
    assert value(explicit, "transport/link/rx/max_message_size") == 4_096_000


def test_tls_listeners_get_a_handshake_timeout_unless_their_endpoint_names_one() -> None:
    settings = ZenohSettings(
        mode="router",
        listen=[
            "tls/0.0.0.0:7447",
            "tls/0.0.0.0:7448#tls_handshake_timeout_ms=900",
            "tls/0.0.0.0:7449#so_rcvbuf=65536",
            "tcp/127.0.0.1:7450",
        ],
        accept_timeout_ms=3000,
    )
    assert value(build_config(settings), "listen/endpoints") == [
        "tls/0.0.0.0:7447#tls_handshake_timeout_ms=3000",
        "tls/0.0.0.0:7448#tls_handshake_timeout_ms=900",
        "tls/0.0.0.0:7449#so_rcvbuf=65536;tls_handshake_timeout_ms=3000",
        "tcp/127.0.0.1:7450",
    ]


def test_a_peer_listens_only_where_it_is_told_to_unless_scouting_is_on(tmp_path: Path) -> None:
    assert value(build_config(ZenohSettings(mode="peer")), "listen/endpoints") == []
    told = ZenohSettings(mode="peer", listen=["tcp/127.0.0.1:7001"])
    assert value(build_config(told), "listen/endpoints") == ["tcp/127.0.0.1:7001"]
    path = tmp_path / "zenoh.json5"
    path.write_text("{ listen: { endpoints: ['tcp/127.0.0.1:7002'] } }")
    from_file = build_config(ZenohSettings(mode="peer", config_file=path))
    assert value(from_file, "listen/endpoints") == ["tcp/127.0.0.1:7002"]
    scouting = value(build_config(ZenohSettings(mode="peer", scouting=True)), "listen/endpoints")
    assert scouting == value(zenoh.Config(), "listen/endpoints")  # zenoh's default: found, joined
