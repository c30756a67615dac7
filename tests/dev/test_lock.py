"""The dependency lock: this checkout's lock is current and the venv is exactly it; a range edited
in pyproject.toml without ``make lock`` fails ``make lockcheck`` (so ``make test``) saying what to
run; a package outside the lock, or at another version, is named."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
LOCK_SCRIPT = ROOT / "deploy" / "dev" / "lock.py"


def load_lock_module() -> ModuleType:
    """``deploy/dev/lock.py`` as a module (it is a script, not part of the product)."""
    spec = importlib.util.spec_from_file_location("visc_dev_lock", LOCK_SCRIPT)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


lock = load_lock_module()


def checkout_copy(folder: Path) -> Path:
    """The files ``make lockcheck`` reads, copied into ``folder``."""
    for name in ("Makefile", "pyproject.toml", "requirements.lock"):
        shutil.copy2(ROOT / name, folder / name)
    (folder / "deploy" / "dev").mkdir(parents=True)
    shutil.copy2(LOCK_SCRIPT, folder / "deploy" / "dev" / "lock.py")
    return folder


def make_lockcheck(folder: Path) -> subprocess.CompletedProcess[str]:
    """``make lockcheck`` in ``folder`` with this test's interpreter (the project's venv)."""
    return subprocess.run(
        ["make", "--no-print-directory", "-s", "lockcheck", f"BIN={Path(sys.executable).parent}"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_this_checkouts_lock_is_current_and_the_venv_is_exactly_it(tmp_path: Path) -> None:
    result = make_lockcheck(checkout_copy(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "is current and the venv matches it" in result.stdout


def test_the_lock_pins_the_cpu_build_of_torch_and_hashes_every_pin() -> None:
    text = (ROOT / "requirements.lock").read_text()
    assert lock.locked_pins(text)["torch"] == "2.13.0+cpu"
    pins = [line for line in text.splitlines() if lock.PIN.match(line)]
    assert pins
    assert all(line.endswith("\\") for line in pins)


def test_a_range_changed_without_make_lock_fails_lockcheck_saying_what_to_run(
    tmp_path: Path,
) -> None:
    folder = checkout_copy(tmp_path)
    pyproject = folder / "pyproject.toml"
    text = pyproject.read_text()
    edited = re.sub(r'"pydantic>=2\.6,<3"', '"pydantic>=2.6,<2.99"', text)
    assert edited != text
    pyproject.write_text(edited)
    result = make_lockcheck(folder)
    assert result.returncode != 0
    assert "stale" in result.stderr
    assert "run `make lock`" in result.stderr


def test_a_comment_or_reordering_in_pyproject_is_not_a_change(tmp_path: Path) -> None:
    folder = checkout_copy(tmp_path)
    pyproject = folder / "pyproject.toml"
    text = pyproject.read_text()
    pyproject.write_text(
        text.replace('  "pyyaml>=6",\n', "").replace(
            '  "rich>=13",\n', '  "rich>=13",\n  # a comment\n  "pyyaml>=6",\n'
        )
    )
    assert make_lockcheck(folder).returncode == 0


def test_a_lock_edited_by_hand_below_a_range_is_refused() -> None:
    pyproject = lock.read_pyproject(ROOT / "pyproject.toml")
    text = (ROOT / "requirements.lock").read_text()
    version = lock.locked_pins(text)["pydantic"]
    edited = text.replace(f"\npydantic=={version} ", "\npydantic==1.10.0 ")
    with pytest.raises(lock.LockError, match=r"pydantic.*1\.10\.0.*make lock"):
        lock.check_lock(pyproject, edited)


def test_a_lock_without_its_stamp_is_refused() -> None:
    pyproject = lock.read_pyproject(ROOT / "pyproject.toml")
    text = "\n".join(
        line
        for line in (ROOT / "requirements.lock").read_text().splitlines()
        if not line.startswith(lock.STAMP_PREFIX)
    )
    with pytest.raises(lock.LockError, match="make lock"):
        lock.check_lock(pyproject, text)


def test_a_package_the_lock_does_not_name_is_found_in_the_venv(tmp_path: Path) -> None:
    """The venv holds ``six``; a lock without it (stamp intact) fails the venv check, naming it."""
    folder = checkout_copy(tmp_path)
    locked = folder / "requirements.lock"
    text = locked.read_text()
    start = text.index("\nsix==") + 1
    end = text.index("\n", text.index("# via", start)) + 1
    locked.write_text(text[:start] + text[end:])
    result = make_lockcheck(folder)
    assert result.returncode != 0
    assert "six==" in result.stderr
    assert "not in the lock" in result.stderr
    assert "make sync" in result.stderr


def test_venv_differences_names_extra_missing_and_other_versions() -> None:
    problems = lock.venv_differences(
        {"numpy": "2.4.6", "torch": "2.13.0+cpu", "rich": "15.0.0"},
        {"numpy": "2.4.6", "torch": "2.14.1", "requests": "2.34.2", "visc-fleet": "0.1.0"},
        "visc_fleet",
    )
    assert problems == [
        "requests==2.34.2 is installed but not in the lock",
        "rich==15.0.0 is locked but not installed",
        "torch is 2.14.1, the lock says 2.13.0+cpu",
    ]
