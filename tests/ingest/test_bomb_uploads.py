"""Decompression bombs sent to a real ingest are quarantined as ``decompression_bomb``: an input
error with its reason, never ``internal``, never inflated, no traceback logged."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import pytest

from ingest.settings import ValidationSettings
from ingest.validation import reason_code, validate_log
from shared.catalog import LogState
from shared.logs import TopicNames
from shared.store import quarantine_key
from tests.ingest.conftest import Fleet
from tests.ingest.logs import write_drive_log
from tests.shared.logs import bombs
from tests.shared.logs.bombs import GiB, MiB, TiB

CHUNK = 64 * 1024
LIMITS = ValidationSettings()

BOMBS: dict[str, Callable[[], bytes]] = {
    "claims-1tib": lambda: bombs.tiny_claim_bomb(TiB),
    "zstd-1gib": lambda: bombs.inflating_log(GiB),
    "zstd-1gib-claims-1mib": lambda: bombs.inflating_log(GiB, claimed=MiB),
    "lz4-256mib-claims-1mib": lambda: bombs.inflating_log(256 * MiB, "lz4", claimed=MiB),
    "cut-zstd-1gib-claims-1mib": lambda: bombs.inflating_log(GiB, claimed=MiB, cut=50),
}


@pytest.fixture(scope="module")
def bomb_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bombs")
    out = {}
    for name, make in BOMBS.items():
        out[name] = root / f"{name}.mcap"
        out[name].write_bytes(make())
    return out


@pytest.mark.parametrize("name", list(BOMBS))
def test_validation_names_each_bomb_and_keeps_no_facts(
    bomb_files: dict[str, Path], name: str
) -> None:
    reasons, facts = validate_log(bomb_files[name], TopicNames(), LIMITS, GiB)
    assert [reason_code(r) for r in reasons] == ["decompression_bomb"]
    assert reasons[0].startswith("decompression_bomb:chunk at offset ")
    assert facts is None


def test_the_decompression_bounds_are_settings(tmp_path: Path, good_log: Path) -> None:
    assert validate_log(good_log, TopicNames(), LIMITS, GiB)[0] == []
    tight = ValidationSettings(max_chunk_decompressed_bytes=4096)
    reasons, _ = validate_log(good_log, TopicNames(), tight, GiB)
    assert [reason_code(r) for r in reasons] == ["decompression_bomb"]
    assert "over the " in reasons[0]
    assert "-byte bound of one " in reasons[0]
    total = ValidationSettings(max_log_decompressed_bytes=100_000)
    reasons, _ = validate_log(good_log, TopicNames(), total, GiB)
    assert [reason_code(r) for r in reasons] == ["decompression_bomb"]
    assert "would take the log past 100000 bytes decompressed in all" in reasons[0]


@pytest.mark.parametrize("name", ["claims-1tib", "zstd-1gib", "lz4-256mib-claims-1mib"])
def test_a_bomb_upload_is_quarantined_with_its_reason_and_ingest_goes_on(
    fleet: Fleet,
    bomb_files: dict[str, Path],
    good_log: Path,
    caplog: pytest.LogCaptureFixture,
    name: str,
) -> None:
    bomb = bomb_files[name]
    with caplog.at_level(logging.INFO, logger="visc.ingest"):
        reply = fleet.uploader("car-a").upload(name, bomb, CHUNK)

    assert reply.state == "quarantined"
    assert reply.object_key == quarantine_key("car-a", name)
    assert [reason_code(r) for r in reply.reasons] == ["decompression_bomb"]
    record = fleet.catalog.get_log("car-a", name)
    assert record is not None
    assert record.state == LogState.QUARANTINED
    assert fleet.store.get_bytes(reply.object_key) == bomb.read_bytes()  # kept, as sent
    assert fleet.catalog.list_jobs() == []
    assert not [r for r in caplog.records if r.exc_info or "internal" in r.getMessage()]
    again = fleet.uploader("car-a").upload(name, bomb, CHUNK)
    assert (again.state, again.duplicate) == ("quarantined", True)
    honest = fleet.uploader("car-b").upload("honest", good_log, CHUNK)
    assert (honest.state, honest.reasons) == ("committed", ())


def test_an_honest_log_of_large_chunks_still_commits(fleet: Fleet, tmp_path: Path) -> None:
    path = write_drive_log(tmp_path / "big-images.mcap", image_bytes=300_000)
    reply = fleet.uploader("car-a").upload("big-images", path, CHUNK)
    assert (reply.state, reply.reasons) == ("committed", ())
