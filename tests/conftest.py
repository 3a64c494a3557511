"""Shared test fixtures: the real stereo data, free ports, leak checks; the peers rule.

A test skips, with one line naming what is missing, where a real peer it drives is absent
(Chromium, nginx, wrk, Node and its Foxglove client, the real stereo data). Under
``MORDUC_REQUIRE_PEERS=1`` (``.ci/run``) every such skip fails instead: a green CI run has
run them all.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from _pytest.reports import CollectReport, TestReport
from hypothesis import HealthCheck, settings

from server import process

# Hypothesis's per-example deadline is a timed assertion: on a loaded 2-core machine it fails
# tests whose behaviour is right. Speed is the benchmarks' business.
settings.register_profile(
    "morduc", deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
# ``make quick`` (MORDUC_QUICK=1): fewer examples where a test does not set its own number.
settings.register_profile("quick", parent=settings.get_profile("morduc"), max_examples=20)
settings.load_profile("quick" if os.environ.get("MORDUC_QUICK") == "1" else "morduc")

REPO = Path(__file__).resolve().parent.parent
REQUIRE_PEERS = os.environ.get("MORDUC_REQUIRE_PEERS") == "1"
"""Set by ``.ci/run``: a skip for a missing peer is a failure."""


def _fail_the_skip(report: TestReport | CollectReport) -> None:
    if REQUIRE_PEERS and report.skipped:
        longrepr = report.longrepr
        why = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
        report.outcome = "failed"
        report.longrepr = f"MORDUC_REQUIRE_PEERS=1 and this would skip: {why}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    outcome = yield
    _fail_the_skip(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Any:
    outcome = yield
    _fail_the_skip(outcome.get_result())


FIXTURES = REPO / "fixtures"


def load_module(path: Path) -> ModuleType:
    """A helper module of the tests or tools by its path, loaded once under its file's stem.

    With ``--import-mode=importlib`` test folders are not packages; helpers that other code
    imports by that name (``bench/_wrk.py`` imports ``_load``), or whose dataclasses look their
    module up, need it registered.
    """
    loaded = sys.modules.get(path.stem)
    if loaded is not None and getattr(loaded, "__file__", None) == str(path):
        return loaded
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def wait_until(condition: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Poll ``condition`` every 20 ms for up to ``timeout_s``; whether it came true."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def data_root() -> Path:
    """Where the real stereo data lives: ``MORDUC_DATA`` or ``../shared/data``."""
    return Path(os.environ.get("MORDUC_DATA", REPO.parent / "shared" / "data"))


def real_data(*parts: str) -> Path:
    """A folder of the real data; where it is absent, a skip in one line saying how to get it."""
    folder = data_root().joinpath(*parts)
    if not folder.is_dir():
        pytest.skip(
            f"real data not found: no {folder}; put the project's shared/data beside the "
            "checkout (../shared/data) or set MORDUC_DATA to a copy of it"
        )
    return folder


@pytest.fixture
def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    return process.free_port()
