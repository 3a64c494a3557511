"""bench_server's bookkeeping: which wrk rounds its figures are of, and the steal it reads."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]

load_module(REPO / "bench" / "_load.py")  # bench_server imports these by their names
load_module(REPO / "bench" / "_results.py")
wrk: Any = load_module(REPO / "bench" / "_wrk.py")
bench: Any = load_module(REPO / "bench" / "bench_server.py")


def runs(rps: list[float], stolen: list[float]) -> Any:
    """A server's share of a row: one-second runs at ``rps``, each losing ``stolen``."""
    share = bench.Runs("http://127.0.0.1:1", pid=1)
    for rate, steal in zip(rps, stolen, strict=True):
        share.results.append(wrk.WrkResult(int(rate), 1.0, 0, 1.0, 2.0, 3.0))
        share.cpu.append(rate * 1e-4)  # 100 us a request
        share.stolen.append(steal)
    return share


def test_the_figures_are_the_clean_rounds_and_every_round_is_kept_beside_them() -> None:
    limit = bench.STEAL_LIMIT
    ours = runs([900, 500, 950, 880, 910, 930, 400], [0, 0.2, 0, limit, 0, 0, 0])
    bare = runs([1000] * 7, [0, 0, 0, 0, 0.1, 0, 0.05])
    paired = bench.Paired.of(ours, bare)
    assert paired.clean == 4  # 0, 2, 3 and 5: 1, 4 and 6 lost more than the limit in one run
    assert paired.all_rps == [0.9, 0.5, 0.95, 0.88, 0.91, 0.93, 0.4]
    # four clean rounds are fewer than a row needs: its figures are every round's, marked
    assert bench.MIN_CLEAN == 5 and paired.of_every_round
    assert paired.rounds == list(range(7)) and paired.rps == paired.all_rps
    assert paired.rounds_label() == "4/7*"

    ours = runs([900, 500, 950, 880, 910, 930, 400, 890], [0, 0.2, 0, 0, 0, 0, 0, 0])
    bare = runs([1000] * 8, [0, 0, 0, 0, 0.1, 0, 0.05, 0])
    paired = bench.Paired.of(ours, bare)
    assert paired.rounds == [0, 2, 3, 5, 7] and not paired.of_every_round
    assert paired.rps == [0.9, 0.95, 0.88, 0.93, 0.89]
    assert paired.cpu == pytest.approx([1.0] * 5)  # the same CPU per request as bare
    assert paired.rounds_label() == "5/8"
    assert paired.shown() == "0.90 0.88-0.95"


def test_the_machine_s_stolen_ticks_are_a_share_of_all_of_them() -> None:
    before = wrk.machine_ticks()
    sum(range(200_000))  # some CPU time passes
    after = wrk.machine_ticks()
    assert 0 <= before[0] <= before[1]
    assert after[0] >= before[0] and after[1] >= before[1]
    meter = wrk.CpuMeter()
    meter.start()
    assert meter.stop() == []
    assert 0.0 <= meter.stolen <= 1.0
