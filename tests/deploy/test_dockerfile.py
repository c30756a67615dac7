"""deploy/container/Dockerfile builds the image every role runs, the way the README installs.

No container engine runs here, so these read the file: its instructions and what they install.
"""

from __future__ import annotations

import json
import re

from tests.deploy.deployfiles import DEPLOY

DOCKERFILE = DEPLOY / "container" / "Dockerfile"
IGNORE = DEPLOY / "container" / "Dockerfile.dockerignore"


def instructions() -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` pairs, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    lines = [line.strip() for line in text.splitlines()]
    return [
        (line.split(None, 1)[0].upper(), line.split(None, 1)[1])
        for line in lines
        if line and not line.startswith("#")
    ]


def test_the_image_is_python_3_11_slim_and_runs_visc_as_a_user() -> None:
    steps = instructions()
    assert steps[0] == ("ARG", "PYTHON_IMAGE=python:3.11-slim-bookworm")
    assert ("FROM", "${PYTHON_IMAGE}") in steps
    users = [args for name, args in steps if name == "USER"]
    assert users == ["10001:10001"]
    assert json.loads(dict(steps)["ENTRYPOINT"]) == ["visc"]
    last_user = max(i for i, (name, _a) in enumerate(steps) if name == "USER")
    assert all(name != "RUN" for name, _a in steps[last_user:]), "RUN after USER runs as visc"


def test_python_packages_come_only_from_the_lock_with_hashes() -> None:
    commands = [
        " ".join(command.split())
        for name, args in instructions()
        if name == "RUN"
        for command in args.split("&&")
    ]
    installs = [c.split("pip install ", 1)[1] for c in commands if "pip install " in c]
    assert installs == [
        "-q --no-deps --require-hashes -r requirements.lock",
        "-q --no-deps --no-build-isolation -e .",
    ]
    assert ("COPY", "requirements.lock ./") in instructions()


def test_it_installs_the_runtime_system_packages_of_install_sysdeps() -> None:
    script = (DEPLOY / "dev" / "install-sysdeps.sh").read_text()
    listed = set(re.search(r"for pkg in ([^;]+);", script).group(1).split())  # type: ignore[union-attr]
    runs = " ".join(args for name, args in instructions() if name == "RUN")
    apt = set(re.search(r"--no-install-recommends ([^&]+)", runs).group(1).split())  # type: ignore[union-attr]
    # the database is its own service; openssl makes the fleet's secrets on the operator's side
    assert apt == listed - {"postgresql", "openssl"}


def test_the_build_context_leaves_out_venvs_vcs_keys_and_secrets() -> None:
    ignored = {line for line in IGNORE.read_text().splitlines() if line and line[0] != "#"}
    assert {".git", ".venv", "**/*.key", "deploy/compose/secrets"} <= ignored
