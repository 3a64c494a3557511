"""One import direction: ``commandline`` and ``protocol`` at the bottom, ``server`` and
``client`` on them, and neither of those two on the other (an AST walk, imports inside
functions and ``importlib.import_module("...")`` with a literal name included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
OURS = frozenset({"protocol", "commandline", "server", "client", "tests", "bench", "tools"})
"""Every top-level name of this repository a package could import."""
ALLOWED: dict[str, frozenset[str]] = {
    "commandline": frozenset({"commandline"}),
    "protocol": frozenset({"protocol"}),
    "server": frozenset({"server", "protocol", "commandline"}),
    "client": frozenset({"client", "protocol", "commandline"}),
}
"""What each package may import of ours (``bench/`` and ``tools/`` are free)."""


def imported_packages(source: str, package: str) -> list[tuple[int, str]]:
    """``(line, top-level name)`` of every import in ``source``, a module of ``package``."""
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name.partition(".")[0]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            top = package if node.level else (node.module or "").partition(".")[0]
            found.append((node.lineno, top))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute | ast.Name)
            and (node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id)
            in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.lineno, node.args[0].value.partition(".")[0]))
    return found


def violations(source: str, package: str, where: str) -> list[str]:
    """One line per import ``package`` may not make."""
    return [
        f"{where}:{line}: {package} imports {top}"
        for line, top in imported_packages(source, package)
        if top in OURS and top not in ALLOWED[package]
    ]


def test_each_package_imports_only_what_lies_below_it() -> None:
    found: list[str] = []
    modules = 0
    for package in ALLOWED:
        for path in sorted((REPO / package).rglob("*.py")):
            modules += 1
            found += violations(path.read_text(), package, str(path.relative_to(REPO)))
    assert modules > 100  # the walk saw the packages
    assert not found, "\n".join(found)


@pytest.mark.parametrize(
    ("package", "source", "expected"),
    [
        ("client", "def main():\n    from server.cliargs import positive\n", ["server"]),
        ("client", "import server.app as app\n", ["server"]),
        ("client", "import importlib\nimportlib.import_module('server.cli')\n", ["server"]),
        ("protocol", "from client import fusion\n", ["client"]),
        ("commandline", "from protocol.errors import ProtocolError\n", ["protocol"]),
        ("server", "from tests.conftest import wait_until\n", ["tests"]),
        ("server", "from . import images\nfrom protocol import headers\nimport numpy\n", []),
        ("client", "from commandline.parser import OneLineParser\n", []),
    ],
)
def test_the_walk_finds_what_it_must(package: str, source: str, expected: list[str]) -> None:
    assert [line.rpartition(" ")[2] for line in violations(source, package, "m.py")] == expected
