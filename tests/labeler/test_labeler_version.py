"""The labeler's version and every default that names it move together: a job queued by the
catalog's or the ingest's default is one the labeler's workers claim."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ingest.settings import IngestSection
from shared.catalog import DEFAULT_LABELER_VERSION
from supervision.config import LABELER_VERSION

ROOT = Path(__file__).resolve().parents[2]


def test_the_catalogs_default_labeler_version_is_the_labelers() -> None:
    assert DEFAULT_LABELER_VERSION == LABELER_VERSION


def test_the_ingests_default_and_deployed_labeler_version_are_the_labelers() -> None:
    assert IngestSection().labeler_version == LABELER_VERSION
    deployed = tomllib.loads((ROOT / "deploy" / "settings" / "ingest.toml").read_text())
    assert deployed["ingest"]["labeler_version"] == LABELER_VERSION
