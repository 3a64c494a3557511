"""bench_tunings' rule: a tuning shows only beyond the same code's own spread."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]

for helper in ("_load", "_results", "_wrk", "bench_server"):  # imported by these names
    load_module(REPO / "bench" / f"{helper}.py")
tunings: Any = load_module(REPO / "bench" / "bench_tunings.py")
without: Any = load_module(REPO / "bench" / "_without.py")


def test_a_tuning_shows_past_the_threshold_and_past_the_same_codes_spread() -> None:
    assert tunings.shows(1.05, 1.01, "above")  # 5% more req/s, two processes 1% apart
    assert not tunings.shows(1.02, 1.00, "above")  # under the threshold
    assert not tunings.shows(1.08, 1.10, "above")  # the same code differed by more
    assert not tunings.shows(1.08, 0.90, "above")  # ... either way
    assert tunings.shows(0.90, 1.02, "below")  # a tenth less CPU
    assert not tunings.shows(0.95, 0.94, "below")


def test_every_tuning_measured_can_be_taken_out() -> None:
    assert set(tunings.SERVER_TUNINGS) | set(tunings.CLIENT_TUNINGS) | {tunings.SAME} == set(
        without.TUNINGS
    )
