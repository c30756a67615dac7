"""The ``visc train`` / ``visc eval`` words: subcommands from entry-point groups."""

from __future__ import annotations

import argparse
from importlib.metadata import EntryPoint

import pytest

from shared.errors import UnavailableError
from visc.commands.groups import _unavailable, add_group


def test_a_group_without_entry_points_prints_its_usage(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="visc")
    add_group(parser.add_subparsers(), "train", "train a model", "visc.no-such-group")
    args = parser.parse_args(["train"])
    assert args.func(args) == 2
    assert "usage: visc train" in capsys.readouterr().out


def test_an_entry_point_that_does_not_import_is_listed_and_refuses_to_run() -> None:
    parser = argparse.ArgumentParser(prog="visc")
    sub = parser.add_subparsers()
    entry = EntryPoint(name="odometer", value="no.such.module", group="visc.train")
    _unavailable(sub, entry, ModuleNotFoundError("No module named 'no'"))
    args = parser.parse_args(["odometer"])
    with pytest.raises(UnavailableError, match=r"no\.such\.module cannot be imported"):
        args.func(args)
