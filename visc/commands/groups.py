"""Subcommands from entry-point groups: the ``visc`` word itself, ``visc train`` and ``visc eval``.

Each package adds its commands to an entry-point group (``visc.commands``, ``visc.train``,
``visc.eval``), so ``shared`` imports none of them and none imports another. Only what a command
line needs is imported: the one subcommand it names, or, for a listing (``visc --help``,
``visc eval``), nothing at all — the list shows each command's help line, read from its module's
source. A registered module that cannot be imported (a package not installed, or work in
progress) does not take the other subcommands down: its subcommand stays listed and, when run,
says why it is unavailable (exit code 5).
"""

from __future__ import annotations

import argparse
import ast
import inspect
from collections.abc import Sequence
from importlib import import_module
from importlib.metadata import EntryPoint, entry_points
from importlib.util import find_spec
from pathlib import Path
from types import ModuleType

from shared.errors import UnavailableError

SubParsers = argparse._SubParsersAction  # type: ignore[type-arg,unused-ignore]

# Global options that take a value, so the subcommand can be found without a full parse.
_VALUED_OPTIONS = frozenset({"--config", "--data-dir", "--log-level"})


def split_command(argv: Sequence[str], names: set[str]) -> tuple[str | None, list[str]]:
    """The subcommand named in ``argv`` (its first positional token, if one of ``names``) and
    the tokens after it."""
    tokens = list(argv)
    index = 0
    while index < len(tokens):
        token = tokens[index]
        if token in _VALUED_OPTIONS:
            index += 2
        elif token.startswith("-"):
            index += 1
        else:
            return (token, tokens[index + 1 :]) if token in names else (None, [])
    return None, []


def requested_command(argv: Sequence[str], names: set[str]) -> str | None:
    """The subcommand named in ``argv`` (the first positional token), if it is one of ``names``."""
    return split_command(argv, names)[0]


def command_summary(target: str, name: str) -> str:
    """The help line of subcommand ``name`` in module ``target``, read from its source without
    importing it (only its parent packages are): the ``help`` its ``register`` gives the parser
    named ``name`` (a literal), else the first line of the module's docstring."""
    try:
        spec = find_spec(target)
    except (ImportError, ValueError) as err:
        return f"(unavailable: {target} cannot be found: {err})"
    if spec is None or spec.origin is None:
        return f"(unavailable: {target} cannot be found)"
    try:
        tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, UnicodeDecodeError, ValueError):
        return ""
    return _literal_help(tree, name) or _docstring_line(tree)


def _literal_help(tree: ast.Module, name: str) -> str | None:
    # add_parser("NAME", help="...") or add_group(subparsers, "NAME", "help", ...)
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        strings = [a.value for a in node.args if isinstance(a, ast.Constant)]
        if not strings or strings[0] != name:
            continue
        for keyword in node.keywords:
            if keyword.arg == "help" and isinstance(keyword.value, ast.Constant):
                return str(keyword.value.value)
        if len(strings) > 1 and isinstance(strings[1], str):
            return strings[1]
    return None


def _docstring_line(tree: ast.Module) -> str:
    doc = ast.get_docstring(tree)
    line = doc.strip().splitlines()[0] if doc else ""
    label, sep, rest = line.partition(": ")
    if sep and label.startswith("``"):
        line = rest
    return line.replace("``", "").rstrip(".")


def add_entry_commands(
    subparsers: SubParsers, group: str, argv: Sequence[str] | None = None
) -> None:
    """One subcommand per entry point of ``group``, sorted by name.

    ``argv`` None: every module is imported (a complete parser). ``argv`` naming one of them:
    only that module is imported and given the tokens after its name. ``argv`` naming none
    (a help request, a bare word, a typo): each is listed by its docstring, none is imported.
    """
    entries = sorted(entry_points(group=group), key=lambda e: e.name)
    wanted, rest = (None, []) if argv is None else split_command(argv, {e.name for e in entries})
    for entry in entries:
        if argv is not None and wanted is None:
            subparsers.add_parser(entry.name, help=command_summary(entry.value, entry.name))
        elif wanted is None or entry.name == wanted:
            try:
                module = import_module(entry.value)
            except ImportError as err:
                _unavailable(subparsers, entry, err)
                continue
            _register(module, subparsers, None if argv is None else rest)


def _register(module: ModuleType, subparsers: SubParsers, rest: Sequence[str] | None) -> None:
    # A command word with subcommands of its own (``visc train``) takes the tokens after it.
    if "argv" in inspect.signature(module.register).parameters:
        module.register(subparsers, argv=rest)
    else:
        module.register(subparsers)


def _unavailable(subparsers: SubParsers, entry: EntryPoint, err: Exception) -> None:
    """A stand-in for a subcommand whose module cannot be imported: listed, and refuses to run."""
    parser = subparsers.add_parser(
        entry.name, help=f"(unavailable: {entry.value} does not import)", add_help=False
    )
    parser.add_argument("rest", nargs=argparse.REMAINDER)

    def refuse(args: argparse.Namespace) -> int:
        raise UnavailableError(
            f"{entry.name}: {entry.value} cannot be imported: {err} (is the installation complete?)"
        ) from err

    parser.set_defaults(func=refuse)


def add_group(
    subparsers: SubParsers,
    name: str,
    help_text: str,
    group: str,
    argv: Sequence[str] | None = None,
) -> argparse.ArgumentParser:
    """Add ``visc NAME`` with one subcommand per entry point of ``group`` (``argv``: the tokens
    after ``NAME``, as for :func:`add_entry_commands`)."""
    parser: argparse.ArgumentParser = subparsers.add_parser(name, help=help_text)
    sub = parser.add_subparsers(
        dest=f"{name}_command", metavar="WHAT", title=f"what to {name} ({group} entry points)"
    )
    add_entry_commands(sub, group, argv)

    def usage(args: argparse.Namespace) -> int:
        parser.print_help()
        return 2

    parser.set_defaults(func=usage)
    return parser
