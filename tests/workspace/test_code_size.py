"""Sizes a next engineer can read: no function in ``ros2_ws/src`` over 80 lines, no module over 600.

Lengths are read with ``ast`` (a function from its ``def`` line, decorators excluded, to its last
line, docstring and nested functions included; a module by its lines). ``ALLOWED`` names the few
that are better whole, each with its reason; an entry that no longer needs its place is an error
too, so the list only shrinks.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

from support import REPO_ROOT

SRC = REPO_ROOT / "ros2_ws" / "src"
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 600

#: "path relative to ros2_ws/src" or "path::function" -> why it is better whole
ALLOWED: dict[str, str] = {}


def sources(root: Path) -> list[Path]:
    """The package sources under ``root`` (not colcon's build or install trees)."""
    return sorted(p for p in root.rglob("*.py") if not {"build", "install", "log"} & set(p.relative_to(root).parts))


def oversized(root: Path) -> dict[str, int]:
    """Every module over ``MAX_MODULE_LINES`` and function over ``MAX_FUNCTION_LINES`` under ``root``."""
    found: dict[str, int] = {}
    for path in sources(root):
        name = path.relative_to(root).as_posix()
        text = path.read_text()
        if (lines := len(text.splitlines())) > MAX_MODULE_LINES:
            found[name] = lines
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                if (length := node.end_lineno - node.lineno + 1) > MAX_FUNCTION_LINES:
                    found[f"{name}::{node.name}"] = length
    return found


def test_no_function_over_80_lines_and_no_module_over_600():
    found = oversized(SRC)
    unexplained = {name: size for name, size in found.items() if name not in ALLOWED}
    assert not unexplained, f"split these (lines): {unexplained}"
    assert set(ALLOWED) <= set(found), f"no longer oversized, drop from ALLOWED: {sorted(set(ALLOWED) - set(found))}"


def test_the_checker_finds_a_long_function_and_a_long_module(tmp_path):
    body = "\n".join(f"    x{k} = {k}" for k in range(MAX_FUNCTION_LINES))
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "long.py").write_text(f"def long():\n{body}\n\n\ndef short():\n    return 1\n")
    (tmp_path / "pkg" / "big.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "copy.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    nested = textwrap.indent(f"def inner():\n{body}\n", "    ")
    (tmp_path / "pkg" / "nested.py").write_text(f"class C:\n{nested}")
    assert oversized(tmp_path) == {
        "pkg/big.py": MAX_MODULE_LINES + 1,
        "pkg/long.py::long": MAX_FUNCTION_LINES + 1,
        "pkg/nested.py::inner": MAX_FUNCTION_LINES + 1,
    }
