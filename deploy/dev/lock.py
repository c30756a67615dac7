"""The dependency lock's stamp and its staleness check (``make lock``, ``make lockcheck``).

``requirements.lock`` is written by pip-compile from ``pyproject.toml``. This script adds one
line to it, the SHA-256 of the dependency declarations it was made from (``stamp``), and checks
(``check``) that:

- ``pyproject.toml``'s declarations still hash to that stamp (a range edited without a new lock
  is stale even when the old pins happen to satisfy it);
- every declared requirement has a pin in the lock that satisfies it;
- the virtual environment running this script holds exactly the locked packages at the locked
  versions, nothing more (the project itself, installed editable, aside).

Every failure says what to run. Standard library plus ``packaging`` only: it runs in the venv.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import json
import re
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[2]
STAMP_PREFIX = "# pyproject-inputs-sha256: "
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")
RELOCK = "run `make lock` to make a new lock (then commit requirements.lock)"
RESYNC = "run `make sync` to put the venv back on the lock"


class LockError(RuntimeError):
    """The lock or the venv does not match; the message says what to run."""


def declared_inputs(pyproject: Mapping[str, Any]) -> dict[str, Any]:
    """The parts of ``pyproject.toml`` that decide what the lock holds."""
    project = pyproject.get("project", {})
    return {
        "requires-python": project.get("requires-python", ""),
        "dependencies": sorted(project.get("dependencies", [])),
        "optional-dependencies": {
            extra: sorted(reqs) for extra, reqs in project.get("optional-dependencies", {}).items()
        },
        "build-system": sorted(pyproject.get("build-system", {}).get("requires", [])),
    }


def inputs_digest(pyproject: Mapping[str, Any]) -> str:
    """SHA-256 of the declarations, independent of comments, order and formatting."""
    canonical = json.dumps(declared_inputs(pyproject), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def read_pyproject(path: Path) -> dict[str, Any]:
    """``pyproject.toml`` parsed."""
    with path.open("rb") as f:
        return tomllib.load(f)


def locked_pins(lock_text: str) -> dict[str, str]:
    """``{canonical name: version}`` of every ``name==version`` line of the lock."""
    pins: dict[str, str] = {}
    for line in lock_text.splitlines():
        match = PIN.match(line)
        if match:
            pins[canonicalize_name(match[1])] = match[2]
    return pins


def stamped_digest(lock_text: str) -> str | None:
    """The digest line that ``stamp`` wrote, or None when there is none."""
    for line in lock_text.splitlines():
        if line.startswith(STAMP_PREFIX):
            return line[len(STAMP_PREFIX) :].strip()
    return None


def stamp(lock: Path, pyproject: Path) -> None:
    """Write (or replace) the digest line, just after pip-compile's header."""
    lines = [line for line in lock.read_text().splitlines() if not line.startswith(STAMP_PREFIX)]
    header_end = next((i for i, line in enumerate(lines) if not line.startswith("#")), len(lines))
    lines.insert(header_end, STAMP_PREFIX + inputs_digest(read_pyproject(pyproject)))
    lock.write_text("\n".join(lines) + "\n")


def declared_requirements(pyproject: Mapping[str, Any]) -> list[Requirement]:
    """Runtime, every extra and the build system's requirements, as the lock must satisfy."""
    inputs = declared_inputs(pyproject)
    texts = list(inputs["dependencies"]) + list(inputs["build-system"])
    for reqs in inputs["optional-dependencies"].values():
        texts.extend(reqs)
    return [Requirement(text) for text in texts]


def check_lock(pyproject: Mapping[str, Any], lock_text: str) -> None:
    """Raise :class:`LockError` unless the lock was made from these declarations and covers them."""
    stamped = stamped_digest(lock_text)
    if stamped is None:
        raise LockError(f"requirements.lock has no '{STAMP_PREFIX.strip()}' line: {RELOCK}")
    if stamped != inputs_digest(pyproject):
        raise LockError(
            "requirements.lock is stale: the dependencies in pyproject.toml changed since it "
            f"was made; {RELOCK}"
        )
    pins = locked_pins(lock_text)
    problems = []
    for req in declared_requirements(pyproject):
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        version = pins.get(canonicalize_name(req.name))
        if version is None:
            problems.append(f"{req} is not in the lock")
        elif not req.specifier.contains(Version(version), prereleases=True):
            problems.append(f"{req} is not met by the locked {req.name}=={version}")
    if problems:
        raise LockError(
            "requirements.lock does not cover pyproject.toml: "
            + "; ".join(problems)
            + f"; {RELOCK}"
        )


def venv_differences(
    locked: Mapping[str, str], installed: Mapping[str, str], project: str
) -> list[str]:
    """What the installed set has that the lock does not say, one line each (empty: equal)."""
    project = canonicalize_name(project)
    problems = []
    for name in sorted(set(locked) | set(installed)):
        if name == project:
            continue
        want, have = locked.get(name), installed.get(name)
        if want is None:
            problems.append(f"{name}=={have} is installed but not in the lock")
        elif have is None:
            problems.append(f"{name}=={want} is locked but not installed")
        elif Version(want) != Version(have):
            problems.append(f"{name} is {have}, the lock says {want}")
    return problems


def installed_distributions() -> dict[str, str]:
    """``{canonical name: version}`` of what this interpreter's environment holds."""
    found: dict[str, str] = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        if name:
            found.setdefault(canonicalize_name(name), dist.version)
    return found


def check_venv(lock_text: str, project: str) -> None:
    """Raise :class:`LockError` unless this environment holds exactly the locked packages."""
    if sys.prefix == sys.base_prefix:
        raise LockError(f"{sys.executable} is not a virtual environment; run it from .venv")
    problems = venv_differences(locked_pins(lock_text), installed_distributions(), project)
    if problems:
        shown = problems[:20] + ([f"and {len(problems) - 20} more"] if len(problems) > 20 else [])
        raise LockError(
            f"the venv at {sys.prefix} does not match requirements.lock: "
            + "; ".join(shown)
            + f"; {RESYNC}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["stamp", "check"])
    parser.add_argument("--pyproject", type=Path, default=ROOT / "pyproject.toml")
    parser.add_argument("--lock", type=Path, default=ROOT / "requirements.lock")
    parser.add_argument("--no-venv", action="store_true", help="check the lock file only")
    args = parser.parse_args(argv)
    if args.action == "stamp":
        stamp(args.lock, args.pyproject)
        return 0
    try:
        if not args.lock.is_file():
            raise LockError(f"{args.lock} is missing; {RELOCK}")
        pyproject = read_pyproject(args.pyproject)
        lock_text = args.lock.read_text()
        check_lock(pyproject, lock_text)
        if not args.no_venv:
            check_venv(lock_text, pyproject["project"]["name"])
    except LockError as err:
        print(f"lockcheck: {err}", file=sys.stderr)
        return 1
    venv = "" if args.no_venv else " and the venv matches it"
    print(f"lockcheck: {args.lock.name} is current{venv} ({len(locked_pins(lock_text))} packages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
