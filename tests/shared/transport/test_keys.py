"""The VISC key space: builders, the ingest key parser, and ids that must never become keys."""

from __future__ import annotations

import pytest
import zenoh

from shared.errors import InvalidInputError
from shared.transport.errors import KeySpaceError
from shared.transport.keys import (
    FED_PREFIX,
    FED_ROUND_SELECTOR,
    FLEET_SELECTOR,
    INGEST_CHUNK_SELECTOR,
    INGEST_COMMIT_SELECTOR,
    INGEST_FED_SELECTOR,
    INGEST_SELECTOR,
    INGEST_STATUS_SELECTOR,
    KEY_PREFIX,
    MAX_INDEX,
    MODEL_MANIFEST_SELECTOR,
    IngestKey,
    fed_round_key,
    fed_update_key,
    fleet_key,
    fleet_selector,
    ingest_chunk_key,
    ingest_commit_key,
    ingest_status_key,
    model_blob_key,
    model_blob_selector,
    model_manifest_key,
    parse_ingest_key,
)

BAD_IDS = [
    "",
    ".",
    "..",
    "a..b",
    "../etc",
    "a/b",
    "/a",
    "a/",
    "*",
    "**",
    "a*",
    "$*",
    "a$*b",
    "?",
    "a?b",
    "#",
    "a#b",
    "a b",
    " a",
    "a\n",
    "a\x00",
    "-a",
    "_a",
    ".a",
    "a.",
    "é",
    "x" * 65,
]


def test_ingest_keys_follow_the_design() -> None:
    assert KEY_PREFIX == "visc/v1"
    assert ingest_chunk_key("veh-1", "log.2024-01-01", 7) == (
        "visc/v1/ingest/veh-1/log.2024-01-01/chunk/7"
    )
    assert ingest_commit_key("veh-1", "L1") == "visc/v1/ingest/veh-1/L1/commit"
    assert ingest_status_key("veh-1", "L1") == "visc/v1/ingest/veh-1/L1/status"


def test_model_and_fleet_keys_follow_the_design() -> None:
    assert model_manifest_key("sceneflow") == "visc/v1/models/sceneflow/manifest"
    assert model_blob_key("sceneflow", "v3", 0) == "visc/v1/models/sceneflow/v3/blob/0"
    assert model_blob_selector("sceneflow", "v3") == "visc/v1/models/sceneflow/v3/blob/*"
    assert fleet_key("veh-1") == "visc/v1/fleet/veh-1"
    assert fleet_key("veh-1", "alive") == "visc/v1/fleet/veh-1/alive"
    assert fleet_key("veh-1", "inference", "sceneflow") == "visc/v1/fleet/veh-1/inference/sceneflow"
    assert fleet_selector("telemetry") == "visc/v1/fleet/*/telemetry"


def test_selectors_match_exactly_their_own_kind_of_key() -> None:
    chunk = ingest_chunk_key("v", "l", 3)
    commit = ingest_commit_key("v", "l")
    status = ingest_status_key("v", "l")
    cases = {
        INGEST_CHUNK_SELECTOR: chunk,
        INGEST_COMMIT_SELECTOR: commit,
        INGEST_STATUS_SELECTOR: status,
    }
    for selector, own in cases.items():
        for key in (chunk, commit, status):
            assert zenoh.KeyExpr(selector).intersects(key) == (key == own)
    assert zenoh.KeyExpr(MODEL_MANIFEST_SELECTOR).intersects(model_manifest_key("m"))
    assert not zenoh.KeyExpr(MODEL_MANIFEST_SELECTOR).intersects(model_blob_key("m", "v", 0))
    assert zenoh.KeyExpr(FLEET_SELECTOR).includes(fleet_key("v", "inference", "m"))


def test_built_keys_are_canonical_zenoh_keys_without_wildcards() -> None:
    for key in (
        ingest_chunk_key("v", "l", MAX_INDEX),
        ingest_commit_key("v", "l"),
        model_blob_key("m", "1.2.3", 4),
        fleet_key("v", "alive"),
    ):
        assert str(zenoh.KeyExpr(key)) == key
        assert not set(key) & set("*$?#")


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        (ingest_chunk_key("veh-1", "L1", 0), IngestKey("veh-1", "L1", "chunk", 0)),
        (ingest_chunk_key("veh-1", "L1", 123), IngestKey("veh-1", "L1", "chunk", 123)),
        (ingest_commit_key("veh-1", "L1"), IngestKey("veh-1", "L1", "commit", None)),
        (ingest_status_key("veh-1", "L1"), IngestKey("veh-1", "L1", "status", None)),
    ],
)
def test_parse_ingest_key_reads_back_every_kind(key: str, expected: IngestKey) -> None:
    assert parse_ingest_key(key) == expected
    vehicle, log, kind, index = parse_ingest_key(key)
    assert (vehicle, log, kind, index) == (
        expected.vehicle,
        expected.log,
        expected.kind,
        expected.index,
    )


@pytest.mark.parametrize(
    "key",
    [
        "",
        "visc/v1/ingest",
        "visc/v1/ingest/",
        "visc/v2/ingest/v/l/commit",
        "visc/v1/models/m/manifest",
        "visc/v1/ingest/v/l",
        "visc/v1/ingest/v/l/chunk",
        "visc/v1/ingest/v/l/chunk/",
        "visc/v1/ingest/v/l/chunk/1/extra",
        "visc/v1/ingest/v/l/commit/1",
        "visc/v1/ingest/v/l/delete",
        "visc/v1/ingest/v/l/chunk/-1",
        "visc/v1/ingest/v/l/chunk/01",
        "visc/v1/ingest/v/l/chunk/1e3",
        "visc/v1/ingest/v/l/chunk/x",
        "visc/v1/ingest/v/l/chunk/*",
        "visc/v1/ingest/v/l/chunk/١",  # a non-ASCII digit
        f"visc/v1/ingest/v/l/chunk/{MAX_INDEX + 1}",
        "visc/v1/ingest/*/l/commit",
        "visc/v1/ingest/v/**/commit",
        "visc/v1/ingest/v/$*/commit",
        "visc/v1/ingest/../l/commit",
        "visc/v1/ingest/v//commit",
        "visc/v1/ingest/v/l/commit/",
        "/visc/v1/ingest/v/l/commit",
    ],
)
def test_parse_ingest_key_refuses_malformed_keys(key: str) -> None:
    with pytest.raises(KeySpaceError, match="invalid"):
        parse_ingest_key(key)


@pytest.mark.parametrize("bad", BAD_IDS)
def test_key_builders_refuse_bad_ids(bad: str) -> None:
    builders = [
        lambda: ingest_chunk_key(bad, "log", 0),
        lambda: ingest_chunk_key("veh", bad, 0),
        lambda: ingest_commit_key(bad, "log"),
        lambda: ingest_status_key("veh", bad),
        lambda: model_manifest_key(bad),
        lambda: model_blob_key(bad, "v1", 0),
        lambda: model_blob_key("m", bad, 0),
        lambda: fleet_key(bad, "alive"),
        lambda: fleet_key("veh", bad),
        lambda: fleet_selector(bad),
    ]
    for build in builders:
        with pytest.raises(InvalidInputError):
            build()


@pytest.mark.parametrize("bad", BAD_IDS)
def test_parse_ingest_key_refuses_bad_ids_inside_keys(bad: str) -> None:
    for key in (
        f"visc/v1/ingest/{bad}/log/chunk/0",
        f"visc/v1/ingest/veh/{bad}/commit",
        f"visc/v1/ingest/veh/{bad}/status",
    ):
        with pytest.raises(KeySpaceError):
            parse_ingest_key(key)


@pytest.mark.parametrize("index", [-1, MAX_INDEX + 1, True, 1.0, "1", None])
def test_indexes_must_be_small_non_negative_integers(index: object) -> None:
    with pytest.raises(KeySpaceError, match="index"):
        ingest_chunk_key("v", "l", index)  # type: ignore[arg-type]
    with pytest.raises(KeySpaceError, match="index"):
        model_blob_key("m", "v", index)  # type: ignore[arg-type]


def test_federated_keys_follow_the_contract() -> None:
    assert FED_PREFIX == "visc/v1/fed"
    assert fed_round_key("sceneflow") == "visc/v1/fed/sceneflow/round"
    assert fed_update_key("veh-1", "r1") == "visc/v1/ingest/veh-1/fed/r1/update"
    assert zenoh.KeyExpr(INGEST_FED_SELECTOR).intersects(fed_update_key("veh-1", "r1"))
    assert zenoh.KeyExpr(FED_ROUND_SELECTOR).intersects(fed_round_key("m"))
    assert zenoh.KeyExpr(INGEST_SELECTOR).includes(INGEST_FED_SELECTOR)


def test_parse_ingest_key_reads_a_federated_update_key() -> None:
    parsed = parse_ingest_key(fed_update_key("veh-1", "r-7"))
    assert parsed == IngestKey("veh-1", "r-7", "fed_update", None)


def test_fed_update_keys_are_never_chunk_commit_or_status_keys() -> None:
    update = fed_update_key("v", "r1")
    for selector in (INGEST_CHUNK_SELECTOR, INGEST_COMMIT_SELECTOR, INGEST_STATUS_SELECTOR):
        assert not zenoh.KeyExpr(selector).intersects(update)
    # A log named "fed" still has ordinary chunk, commit and status keys.
    assert parse_ingest_key(ingest_chunk_key("v", "fed", 3)).kind == "chunk"
    assert parse_ingest_key(ingest_commit_key("v", "fed")).kind == "commit"
    for chunk in (ingest_chunk_key("v", "l", 0), ingest_commit_key("v", "l")):
        assert not zenoh.KeyExpr(INGEST_FED_SELECTOR).intersects(chunk)


def test_round_id_chunk_is_refused_as_ambiguous() -> None:
    with pytest.raises(KeySpaceError, match="chunk"):
        fed_update_key("v", "chunk")
    with pytest.raises(KeySpaceError):
        parse_ingest_key("visc/v1/ingest/v/fed/chunk/update")


@pytest.mark.parametrize("bad", BAD_IDS)
def test_federated_keys_refuse_bad_ids(bad: str) -> None:
    for build in (
        lambda: fed_round_key(bad),
        lambda: fed_update_key(bad, "r1"),
        lambda: fed_update_key("v", bad),
    ):
        with pytest.raises(InvalidInputError):
            build()
    for key in (f"visc/v1/ingest/{bad}/fed/r1/update", f"visc/v1/ingest/v/fed/{bad}/update"):
        with pytest.raises(KeySpaceError):
            parse_ingest_key(key)
