"""The `visc` command: help, version, subcommand registry and clean errors."""

from __future__ import annotations

import argparse
import subprocess
import sys
from importlib.metadata import entry_points

import pytest

from shared import __version__
from shared.cli import ENTRY_POINT_GROUP
from visc.cli import main


def run_visc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "visc", *args], capture_output=True, text=True, timeout=120
    )


def test_version_is_printed() -> None:
    result = run_visc("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"visc {__version__}"


def test_help_lists_every_registered_subcommand() -> None:
    result = run_visc("--help")
    assert result.returncode == 0
    names = [entry.name for entry in entry_points(group=ENTRY_POINT_GROUP)]
    assert "status" in names
    for name in names:
        assert name in result.stdout


def test_no_subcommand_prints_help_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage: visc" in capsys.readouterr().out


def test_a_bad_config_file_is_one_line_with_exit_code_2(tmp_path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.toml"
    bad.write_text('[store]\nbackend = "ftp"\n')
    result = run_visc("--config", str(bad), "status")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith("visc status: error: invalid settings")


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["status"], "status"),
        (["--data-dir", "status", "status", "--json"], "status"),
        (["--config", "x.toml", "--log-level", "debug", "store", "ls"], "store"),
        (["--version"], None),
        (["not-a-command"], None),
        ([], None),
    ],
)
def test_the_requested_subcommand_is_found_without_a_full_parse(
    argv: list[str], expected: str | None
) -> None:
    from visc.commands.groups import requested_command

    assert requested_command(argv, {"status", "store"}) == expected


def test_a_light_subcommand_does_not_import_the_heavy_packages() -> None:
    code = (
        "import sys; from visc.cli import build_parser; build_parser(['status']); "
        "print(sorted(m for m in ('torch', 'cv2', 'gtsam', 'moderngl') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def _modules_after(code: str) -> set[str]:
    probe = f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


@pytest.mark.parametrize("argv", [["--help"], ["eval", "--help"], ["train"], []])
def test_listing_the_subcommands_imports_none_of_them(argv: list[str]) -> None:
    loaded = _modules_after(
        f"from visc.cli import build_parser; build_parser({argv!r}).format_help()"
    )
    assert not loaded & {"torch", "cv2", "gtsam", "zenoh", "moderngl"}
    assert not any(m.endswith((".commands.eval_flow", ".commands.serve")) for m in loaded)


def test_a_group_subcommand_imports_only_its_own_module() -> None:
    loaded = _modules_after("from visc.cli import build_parser; build_parser(['eval', 'real'])")
    assert "trainer.commands.eval_real" in loaded
    assert not loaded & {"trainer.commands.eval_flow", "labeler.commands.eval_odometry"}


def _help_lines(parser: argparse.ArgumentParser) -> dict[str, str | None]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {choice.dest: choice.help for choice in action._choices_actions}


def _group(parser: argparse.ArgumentParser, word: str) -> argparse.ArgumentParser:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices[word]


def test_the_listing_shows_the_help_lines_the_commands_register() -> None:
    from visc.cli import build_parser

    full, listed = build_parser(), build_parser(["--help"])
    assert _help_lines(listed) == _help_lines(full)
    for word in ("train", "eval"):
        assert _help_lines(_group(build_parser([word]), word)) == _help_lines(_group(full, word))


def test_the_tokens_after_the_subcommand_are_split_off() -> None:
    from visc.commands.groups import split_command

    argv = ["--config", "eval", "eval", "flow", "--model", "m"]
    assert split_command(argv, {"eval", "train"}) == ("eval", ["flow", "--model", "m"])
    assert split_command(["--json"], {"eval"}) == (None, [])
