"""Names that explain themselves: no two public classes of the packages share a name.

Two classes with one name read as one concept where there are two, and code that maps errors
by class name (``ingest.service.refusal_reason``) cannot tell them apart. The modules are
read with :mod:`ast`, not imported, so the test sees every module, imported anywhere or not.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = (
    "shared",
    "edge_agent",
    "ingest",
    "labeler",
    "trainer",
    "sim",
    "ego_velocity",
    "radarflow",
)


def public_classes(source: str) -> list[tuple[str, int]]:
    """The public top-level classes (name not starting with ``_``) of a module, with lines."""
    return [
        (node.name, node.lineno)
        for node in ast.parse(source).body
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_")
    ]


def duplicate_classes(root: Path, packages: tuple[str, ...]) -> dict[str, list[str]]:
    """Each public class name defined more than once, with every ``path:line`` defining it."""
    places: dict[str, list[str]] = defaultdict(list)
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            for name, line in public_classes(path.read_text(encoding="utf-8")):
                places[name].append(f"{path.relative_to(root)}:{line}")
    return {name: where for name, where in sorted(places.items()) if len(where) > 1}


def test_no_two_public_classes_of_the_packages_share_a_name() -> None:
    duplicates = duplicate_classes(ROOT, PACKAGES)
    assert not duplicates, "public classes defined more than once (rename one):\n" + "\n".join(
        f"  {name}: {' and '.join(where)}" for name, where in duplicates.items()
    )


def test_the_check_finds_every_module_of_the_packages() -> None:
    seen = {name for package in PACKAGES for p in (ROOT / package).rglob("*.py")
            for name, _ in public_classes(p.read_text(encoding="utf-8"))}  # fmt: skip
    assert {"VISCError", "SpoolLogState", "IngestService", "RoundRunner"} <= seen


def test_a_name_defined_twice_is_reported_with_both_places(tmp_path: Path) -> None:
    (tmp_path / "one").mkdir()
    (tmp_path / "two" / "sub").mkdir(parents=True)
    (tmp_path / "one" / "a.py").write_text("class State:\n    pass\n\n\nclass _Hidden:\n    pass\n")
    (tmp_path / "two" / "sub" / "b.py").write_text(
        '"""Doc."""\n\n\nclass State:\n    pass\n\n\nclass _Private:\n    pass\n'
    )
    (tmp_path / "two" / "c.py").write_text("def f():\n    class State:\n        pass\n")
    assert duplicate_classes(tmp_path, ("one", "two")) == {
        "State": ["one/a.py:1", "two/sub/b.py:4"]
    }
