"""Ingest settings that cannot work together are refused when they are loaded."""

from __future__ import annotations

from pathlib import Path

import pytest

from ingest.settings import REQUEST_HEADROOM_BYTES, IngestSettings
from shared.config import MiB, load_settings
from shared.errors import ConfigError


def test_the_defaults_leave_room_for_the_largest_payload_in_one_zenoh_message() -> None:
    settings = IngestSettings()
    largest = max(settings.ingest.max_chunk_bytes, settings.ingest.fed_max_update_bytes)
    assert largest + REQUEST_HEADROOM_BYTES <= settings.zenoh.max_message_bytes


def test_a_federated_update_limit_over_the_zenoh_message_size_is_refused(tmp_path: Path) -> None:
    config = tmp_path / "visc.toml"
    config.write_text(f"[ingest]\nfed_max_update_bytes = {9 * MiB}\n")

    with pytest.raises(ConfigError, match=r"zenoh\.max_message_bytes .* fed_max_update_bytes"):
        load_settings(IngestSettings, config)


def test_raising_the_zenoh_message_size_with_the_limit_is_accepted(tmp_path: Path) -> None:
    config = tmp_path / "visc.toml"
    config.write_text(
        f"[ingest]\nfed_max_update_bytes = {9 * MiB}\n[zenoh]\nmax_message_bytes = {10 * MiB}\n"
    )

    settings = load_settings(IngestSettings, config)

    assert settings.ingest.fed_max_update_bytes == 9 * MiB


def test_a_chunk_limit_over_the_zenoh_message_size_is_refused(tmp_path: Path) -> None:
    config = tmp_path / "visc.toml"
    config.write_text(f"[zenoh]\nmax_message_bytes = {1 * MiB}\n")

    with pytest.raises(ConfigError, match="max_chunk_bytes"):
        load_settings(IngestSettings, config)
