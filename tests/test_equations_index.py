"""docs/equations.md names the function implementing each thesis equation; every one must exist."""

from __future__ import annotations

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENTRY = re.compile(r"`([\w/]+\.py):([\w.]+)`")


def _defined(path: pathlib.Path) -> set[str]:
    """Qualified names of the functions and classes defined in ``path``."""
    names: set[str] = set()

    def walk(node: ast.AST, prefix: str) -> None:
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(prefix + ch.name)
                walk(ch, prefix + ch.name + ".")

    walk(ast.parse(path.read_text()), "")
    return names


def test_every_listed_function_exists():
    text = (ROOT / "docs" / "equations.md").read_text()
    entries = ENTRY.findall(text)
    assert len(entries) >= 40, "the index lost its entries"
    missing = []
    for rel, qual in entries:
        path = ROOT / rel
        if not path.is_file():
            missing.append(f"{rel} (no such file)")
        elif qual not in _defined(path):
            missing.append(f"{rel}:{qual}")
    assert not missing, "docs/equations.md names what no longer exists: " + ", ".join(missing)


def test_every_chapter_is_indexed():
    text = (ROOT / "docs" / "equations.md").read_text()
    rows = re.findall(r"^\| ([3-6])\.\d", text, re.M)
    assert set(rows) == {"3", "4", "5", "6"}
