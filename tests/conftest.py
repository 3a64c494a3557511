"""Shared test fixtures: the real stereo data, free ports, leak checks."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Hypothesis's per-example deadline is a timed assertion: on a loaded 2-core machine it fails
# tests whose behaviour is right. Speed is the benchmarks' business.
settings.register_profile(
    "morduc", deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
settings.load_profile("morduc")

REPO = Path(__file__).resolve().parent.parent
FIXTURES = REPO / "fixtures"


def data_root() -> Path:
    """Where the real stereo data lives: ``MORDUC_DATA`` or ``../shared/data``."""
    return Path(os.environ.get("MORDUC_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture
def morduc_data() -> Path:
    """The real data folder; skips, saying why, where it is absent."""
    root = data_root()
    if not (root / "stereo").is_dir():
        pytest.skip(f"real stereo data not found under {root} (set MORDUC_DATA)")
    return root


@pytest.fixture
def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port
