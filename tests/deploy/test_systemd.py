"""The systemd units pass ``systemd-analyze verify`` without a warning.

systemd only warns about an unknown key ("Unknown key 'Restrat' in section [Service],
ignoring") and starts the unit anyway, so any output fails the test; a typo injected into a
copy proves it. The units are checked as copies whose ``ExecStart`` binary is ``/bin/true``
(``/opt/visc`` is not installed here), with the worker template as the instance ``@9471``.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.deploy.deployfiles import SYSTEMD

ANALYZE = shutil.which("systemd-analyze")
pytestmark = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")


def installed_copies(directory: Path) -> list[Path]:
    units = []
    for unit in sorted(SYSTEMD.iterdir()):
        name = unit.name.replace("@.service", "@9471.service")
        text = unit.read_text().replace("/opt/visc/.venv/bin/visc", "/bin/true")
        (directory / name).write_text(text)
        units.append(directory / name)
    return units


def verify(units: list[Path]) -> str:
    assert ANALYZE is not None
    done = subprocess.run(
        [ANALYZE, "verify", "--man=no", *map(str, units)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=units[0].parent,
    )
    return (done.stdout + done.stderr).strip() + ("" if done.returncode == 0 else " (failed)")


def test_every_unit_verifies_without_a_warning(tmp_path: Path) -> None:
    units = installed_copies(tmp_path)
    assert {u.name for u in units} >= {
        "visc-router.service",
        "visc-ingest.service",
        "visc-label@9471.service",
        "visc-model-server.service",
        "visc-trainer.service",
        "visc-trainer.timer",
        "visc-edge.service",
    }
    assert verify(units) == ""


def test_an_injected_typo_is_reported(tmp_path: Path) -> None:
    installed_copies(tmp_path)
    router = tmp_path / "visc-router.service"
    router.write_text(router.read_text().replace("Restart=always", "Restrat=always"))
    assert "Restrat" in verify([router])
