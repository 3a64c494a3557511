"""Fixtures for the LMS200 tests: an emulator on a pty, and a leak check."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import pytest


def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Fail a test that leaves an LMS200 thread running or a file descriptor open."""
    fds = _open_fds()
    yield
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        alive = [t.name for t in threading.enumerate() if t.name.startswith("lms200")]
        if not alive:
            break
        time.sleep(0.02)
    assert not alive, f"threads left running: {alive}"
    leaked = _open_fds() - fds
    leaked = {fd for fd in leaked if os.path.exists(f"/proc/self/fd/{fd}")}
    assert not leaked, f"file descriptors left open: {leaked}"
