"""No class in the packages spans more than 300 lines: a class that long holds several jobs."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("protocol", "server", "client", "commandline")
MAX_LINES = 300


def long_classes(source: str, where: str, limit: int = MAX_LINES) -> list[str]:
    """One line per class in ``source`` (nested ones too) longer than ``limit`` lines."""
    return [
        f"{where}:{node.lineno}: {node.name} spans {span} lines (at most {limit})"
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.ClassDef)
        and (span := (node.end_lineno or node.lineno) - node.lineno + 1) > limit
    ]


def test_no_class_spans_more_than_300_lines() -> None:
    found: list[str] = []
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            found += long_classes(path.read_text(), str(path.relative_to(REPO)))
    assert not found, "\n".join(found)


SAMPLE = """class Short:
    a = 1
    b = 2


def f():
    class Inner:
        a = 1
        b = 2
        c = 3
"""


def test_the_scan_counts_a_class_from_its_line_to_its_last_nested_ones_too() -> None:
    assert long_classes(SAMPLE, "m.py", limit=4) == []
    assert long_classes(SAMPLE, "m.py", limit=3) == ["m.py:7: Inner spans 4 lines (at most 3)"]
    assert long_classes(SAMPLE, "m.py", limit=2) == [
        "m.py:1: Short spans 3 lines (at most 2)",
        "m.py:7: Inner spans 4 lines (at most 2)",
    ]
