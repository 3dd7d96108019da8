"""The suite's own shape (tests/conftest.py says why): no test module imports another.

Fixtures shared by several test modules live in a ``conftest.py``; helpers that are not
fixtures live in helper modules (any module of ``tests/`` whose name does not start with
``test_``). Every import in every test module is read with ``ast``, at module level and
inside functions, absolute (``tests.x.test_y``) and relative alike. A planted pair of
modules checks that the check finds such an import.
"""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _module_name(path: Path, root: Path) -> str:
    return ".".join(path.relative_to(root.parent).with_suffix("").parts)


def _imported(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file, relative imports resolved."""
    package = _module_name(path, root).rsplit(".", 1)[0].split(".")
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                stem = package[:len(package) - node.level + 1]
                base = ".".join(stem + ([base] if base else []))
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
    return out


def imports_of_test_modules(root: Path) -> list[str]:
    """'file:line imports module' for each import of a test module from a test module."""
    tests = {_module_name(p, root): p for p in root.rglob("test_*.py")}
    found = []
    for name, path in sorted(tests.items()):
        for line, mod in _imported(path, root):
            if mod in tests and mod != name:
                found.append(f"{path.relative_to(root.parent)}:{line} imports {mod}")
    return found


def test_no_test_module_imports_another():
    found = imports_of_test_modules(TESTS)
    assert not found, "shared fixtures belong in conftest.py, helpers in a helper module:\n" \
        + "\n".join(found)


def test_the_check_finds_an_import_of_a_test_module(tmp_path):
    root = tmp_path / "planted"
    (root / "a").mkdir(parents=True)
    (root / "a" / "test_one.py").write_text("X = 1\n")
    (root / "a" / "helpers.py").write_text("Y = 2\n")
    (root / "test_two.py").write_text("from planted.a.test_one import X\n"
                                      "from planted.a import helpers\n")
    (root / "a" / "test_three.py").write_text("def f():\n    from .test_one import X\n")
    (root / "a" / "test_four.py").write_text("from . import test_one\n")
    assert sorted(imports_of_test_modules(root)) == [
        "planted/a/test_four.py:1 imports planted.a.test_one",
        "planted/a/test_three.py:2 imports planted.a.test_one",
        "planted/test_two.py:1 imports planted.a.test_one",
    ]
