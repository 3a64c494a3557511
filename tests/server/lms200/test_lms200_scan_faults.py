"""Scans stamped when they were measured, and the emulator's scan faults (delay, error codes)."""

from __future__ import annotations

import statistics
import threading
import time
from pathlib import Path

import pytest

from protocol.headers import LaserData
from server.lms200.driver import LMS200Driver
from server.lms200.emulator import LMS200Emulator
from server.lms200.scanner import DAZZLE, Faults, room_scan
from server.sources.base import LaserReading

pytestmark = pytest.mark.timeout(60)


class _MarkedScans:
    """A scan provider whose every scan carries its number in sample 0, timed when measured."""

    def __init__(self) -> None:
        self.measured: dict[int, float] = {}
        self.received: list[tuple[LaserReading, float]] = []
        self._lock = threading.Lock()

    def __call__(self) -> LaserData:
        with self._lock:
            number = len(self.measured) + 1
            self.measured[number] = time.monotonic()
        samples = list(room_scan().samples)
        samples[0] = 1000 + number
        return LaserData(tuple(samples))

    def on_scan(self, reading: LaserReading) -> None:
        self.received.append((reading, time.monotonic()))

    def lags_s(self) -> list[tuple[float, float]]:
        """Per scan received: (stamp less measurement, arrival less measurement)."""
        out = []
        for reading, arrived in self.received:
            measured = self.measured[reading.laser.samples[0] - 1000]
            out.append((reading.stamp - measured, arrived - measured))
        return out


def _collect(link: Path, scans: _MarkedScans, faults: Faults, baud: int, count: int) -> None:
    with LMS200Emulator(scans, link, baud=baud, faults=faults):
        with LMS200Driver(f"{link}?baud={baud}&mode=continuous", on_scan=scans.on_scan):
            deadline = time.monotonic() + 15
            while len(scans.received) < count and time.monotonic() < deadline:
                time.sleep(0.02)
    assert len(scans.received) >= count


def test_a_scan_is_stamped_when_it_was_measured_not_when_it_arrived(tmp_path: Path) -> None:
    # At 9600 baud a scan's 372 bytes take 388 ms on the line.
    scans = _MarkedScans()
    _collect(tmp_path / "lms200", scans, Faults(), 9600, 3)
    lags = scans.lags_s()
    assert all(arrived > 0.3 for _, arrived in lags), lags
    assert statistics.median(abs(stamp) for stamp, _ in lags) < 0.04, lags
    assert all(stamp < arrived - 0.25 for stamp, arrived in lags), lags


def test_a_delivery_delay_holds_each_scan_back(tmp_path: Path) -> None:
    scans = _MarkedScans()
    _collect(tmp_path / "lms200", scans, Faults(delay_ms=200), 38400, 3)
    lags = scans.lags_s()
    # The driver cannot see the delay: its stamp is when the first byte came.
    assert 0.17 < statistics.median(stamp for stamp, _ in lags) < 0.26, lags


@pytest.mark.parametrize(("rate", "code"), [(1.0, DAZZLE), (0.3, 8189)])
def test_error_codes_replace_measured_values(tmp_path: Path, rate: float, code: int) -> None:
    link = tmp_path / "lms200"
    faults = Faults(error_rate=rate, error_code=code, seed=5)
    with LMS200Emulator(link=link, baud=500000, faults=faults) as emulator:
        with LMS200Driver(f"{link}?baud=500000&mode=poll") as driver:
            reading = driver.wait_for_scan(3.0)
        injected = emulator.stats()["error_values"]
    assert reading is not None
    samples = reading.laser.samples
    replaced = [i for i, sample in enumerate(samples) if sample == code]
    if rate == 1.0:
        assert len(replaced) == len(samples)
    else:
        assert 20 < len(replaced) < 100
        kept = [i for i in range(len(samples)) if i not in replaced]
        assert all(samples[i] == room_scan().samples[i] for i in kept)
    assert isinstance(injected, int) and injected >= len(replaced)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"delay_ms": -1.0}, "delay_ms must be"),
        ({"delay_ms": float("nan")}, "delay_ms must be"),
        ({"error_rate": 1.5}, "error_rate must be within 0..1"),
        ({"error_code": 5000}, "error_code must be one of the LMS200 codes 8183..8191"),
    ],
)
def test_scan_faults_are_checked(options: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Faults(**options)  # type: ignore[arg-type]
