"""The development tools in this environment are the ones ``constraints-dev.txt`` pins."""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

CONSTRAINTS = Path(__file__).resolve().parent.parent / "constraints-dev.txt"


def pins() -> dict[str, str]:
    """``name == version`` lines of the constraints file, comments left out."""
    found: dict[str, str] = {}
    for line in CONSTRAINTS.read_text().splitlines():
        text = line.partition("#")[0].strip()
        if text:
            name, sep, version = text.partition("==")
            assert sep, f"constraints-dev.txt: not an exact pin: {line!r}"
            found[name.strip()] = version.strip()
    return found


def test_the_tools_pinned_are_the_tools_installed() -> None:
    pinned = pins()
    assert {"ruff", "mypy", "pytest", "hypothesis", "selenium"} <= set(pinned)
    installed = {name: metadata.version(name) for name in pinned}
    assert installed == pinned, "run `make .venv/.installed` (or raise the pins on purpose)"
