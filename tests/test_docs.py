"""The docs' commands name files that exist: every ``python <folder>/<script>.py`` in the
README and docs/ is a script of this repository (scripts were moved once and the docs kept
the old paths)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = re.compile(r"python3? (?:-m \S+ )?((?:experiments|benchmarks)/[\w/]+\.py)")


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def test_every_script_the_docs_run_exists():
    missing = []
    for doc in _docs():
        for script in COMMAND.findall(doc.read_text()):
            if not (ROOT / script).is_file():
                missing.append(f"{doc.relative_to(ROOT)}: {script}")
    assert not missing, "the docs run scripts that do not exist:\n" + "\n".join(missing)


def test_the_pattern_finds_the_readmes_commands():
    """The check above is only as good as its pattern: it must see the README's own."""
    found = COMMAND.findall((ROOT / "README.md").read_text())
    assert "experiments/train.py" in found


def test_the_module_list_is_the_package():
    """docs/architecture.md lists every module of the package, and only existing files
    (the recipes moved into cpgrl/recipes/ once and the list kept the old paths). (Until
    2026-12-22 it also listed each module's length, which every code edit had to update
    and which said nothing of the design: dropped.)"""
    text = (ROOT / "docs" / "architecture.md").read_text()
    listed = set(re.findall(r"^\| `([\w/]+\.py)` \|", text, re.M))
    package = {p.relative_to(ROOT).as_posix() for p in (ROOT / "cpgrl").rglob("*.py")
               if p.name != "__init__.py" or p.parent.name == "cpgrl"}  # fmt: skip
    assert package - listed == set(), "modules missing from docs/architecture.md"
    assert {p for p in listed if not (ROOT / p).is_file()} == set(), "listed but absent"
