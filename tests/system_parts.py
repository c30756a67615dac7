"""What a test does when a part of the system it needs is missing (EGL, PostgreSQL, real data).

On a developer's machine it skips, saying what is missing. Under ``CI=true`` it fails: CI
installs every part (``.ci/run`` → ``make test`` → ``make sysdeps``) and has ``../shared``, so a
missing part there is a broken set-up, and a suite that passes by skipping proves nothing.
"""

from __future__ import annotations

import os
from typing import NoReturn

import pytest


def in_ci() -> bool:
    """True when the suite runs under CI (``CI=true``, as ``.ci/run`` is started)."""
    return os.environ.get("CI", "").lower() == "true"


def part_missing(reason: str) -> NoReturn:
    """Skip the calling test because ``reason`` — or fail it, under CI."""
    if in_ci():
        pytest.fail(f"CI=true, so this cannot be skipped: {reason}", pytrace=False)
    pytest.skip(reason)
