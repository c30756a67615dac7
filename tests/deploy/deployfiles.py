"""The deploy files as data, for the tests of tests/deploy: paths, YAML documents, commands.

A command line of a deploy file is what follows ``visc`` (compose ``command``, a container's
``args``, a systemd ``ExecStart``); :func:`parse_visc` checks it with the real ``visc`` parser.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from collections.abc import Iterator
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import yaml

from visc.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
K8S = DEPLOY / "k8s"
COMPOSE = DEPLOY / "compose" / "compose.yaml"
SYSTEMD = DEPLOY / "systemd"
SETTINGS = DEPLOY / "settings"
# Commands the deploy files run before they exist (issue 19 builds them): checked once they do.
PENDING = {("train", "fleet")}


def k8s_documents() -> Iterator[tuple[Path, dict[str, Any]]]:
    """Every Kubernetes object of deploy/k8s (the kustomization aside), with its file."""
    for path in sorted(K8S.glob("*.yaml")):
        if path.name == "kustomization.yaml":
            continue
        for doc in yaml.safe_load_all(path.read_text()):
            yield path, doc


def pod_specs() -> Iterator[tuple[str, dict[str, Any]]]:
    """``(workload name, pod spec)`` of every Deployment, StatefulSet and CronJob."""
    for _path, doc in k8s_documents():
        spec = doc.get("spec", {})
        if doc["kind"] in ("Deployment", "StatefulSet"):
            yield doc["metadata"]["name"], spec["template"]["spec"]
        elif doc["kind"] == "CronJob":
            yield doc["metadata"]["name"], spec["jobTemplate"]["spec"]["template"]["spec"]


def compose() -> dict[str, Any]:
    return dict(yaml.safe_load(COMPOSE.read_text()))


def systemd_commands() -> Iterator[tuple[str, list[str], dict[str, str]]]:
    """``(unit, visc argv, Environment=)`` of every unit, instance specifiers filled in."""
    for unit in sorted(SYSTEMD.glob("*.service")):
        text = unit.read_text().replace("%i", "9471").replace("%H", "host-1")
        env: dict[str, str] = {}
        for line in re.findall(r"^Environment=(.+)$", text, re.M):
            key, _, value = line.partition("=")
            env[key] = value
        exec_line = re.search(r"^ExecStart=(\S+) (.*)$", text, re.M)
        assert exec_line is not None, unit
        assert exec_line.group(1) == "/opt/visc/.venv/bin/visc", unit
        yield unit.name, shlex.split(exec_line.group(2)), env


def command_exists(argv: list[str]) -> bool:
    """Whether ``visc ARGV`` names a command that is built (``PENDING`` ones may not be)."""
    if tuple(argv[:2]) not in PENDING:
        return True
    return any(e.name == argv[1] for e in entry_points(group=f"visc.{argv[0]}"))


def parse_visc(argv: list[str]) -> argparse.Namespace:
    """``visc ARGV`` parsed by the real parser; AssertionError with its message if it refuses."""
    parser = build_parser(argv)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return parser.parse_args(argv)
    except SystemExit as stop:
        raise AssertionError(f"visc {shlex.join(argv)}: {err.getvalue().strip()}") from stop
