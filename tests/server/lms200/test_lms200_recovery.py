"""The driver outlives floods, its own bugs and a missing device, and says why it has no scan."""

from __future__ import annotations

import logging
import os
import threading
import time
import tty
from pathlib import Path

import pytest

from protocol.lms200.session import HostSession
from server.errors import DeviceError
from server.lms200.complaints import Complaints
from server.lms200.driver import LMS200Driver
from server.lms200.emulator import LMS200Emulator
from server.lms200.source import LMS200Laser
from tests.conftest import wait_until

pytestmark = pytest.mark.timeout(60)

FLOOD = bytes.fromhex("02802c03b0")
"""STX, the scanner's address, LEN 812 and a reply code: every five bytes a frame start whose
CRC must be checked over 816 bytes."""


class _Flood:
    """A pty behind ``link`` that floods frame starts and never answers."""

    def __init__(self, link: Path) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        link.symlink_to(os.ttyname(self.slave))
        self.link = link
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lms200-test-flood", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        chunk = FLOOD * 64
        while not self._stop.wait(0.01):
            try:
                os.write(self.master, chunk)
                os.read(self.master, 4096)
            except OSError:
                continue

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join()
        self.link.unlink()
        os.close(self.master)
        os.close(self.slave)


def test_a_flood_during_restarts_leaves_a_driver_that_recovers(tmp_path: Path) -> None:
    link = tmp_path / "lms200"
    flood = _Flood(link)
    driver = LMS200Driver(
        f"{link}?baud=38400&mode=continuous",
        ack_timeout_s=0.05,
        silence_s=0.3,
        reconnect_max_s=0.2,
    ).start(wait=False)
    try:
        assert wait_until(lambda: driver.stats()["startups"] >= 3, 10.0), driver.stats()
        assert driver.stats()["bad_crc"] > 0
        flood.close()
        with LMS200Emulator(link=link, baud=38400):
            assert driver.wait_for_scan(10.0) is not None, driver.stats()
            assert driver.connected
        assert driver.stats()["thread_errors"] == 0
    finally:
        driver.close()
        flood.close()


def test_the_reader_survives_an_error_of_its_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    receive = HostSession.receive
    failures = [3]

    def broken(self: HostSession, data: bytes, arrived: float) -> object:
        if failures[0] > 0:
            failures[0] -= 1
            raise IndexError("bytearray index out of range")
        return receive(self, data, arrived)

    monkeypatch.setattr(HostSession, "receive", broken)
    link = tmp_path / "lms200"
    with LMS200Emulator(link=link, baud=500000):
        with caplog.at_level(logging.DEBUG, logger="server.lms200.driver"):
            driver = LMS200Driver(f"{link}?baud=500000&mode=continuous").start(wait=False)
            try:
                assert driver.wait_for_scan(10.0) is not None, driver.stats()
                assert wait_until(lambda: driver.stats()["scans"] >= 10)
                assert driver.stats()["thread_errors"] == 3
            finally:
                driver.close()
    tracebacks = [r for r in caplog.records if r.exc_info is not None]
    assert len(tracebacks) == 1
    assert "reader thread error" in tracebacks[0].getMessage()


def test_a_dead_laser_says_why(tmp_path: Path) -> None:
    link = tmp_path / "lms200"
    laser = LMS200Laser.from_spec(f"lms200:{link}?baud=38400&max_age_ms=300")
    try:
        with LMS200Emulator(link=link, baud=38400) as emulator:
            assert wait_until(lambda: laser.driver.latest() is not None, 8.0)
            assert laser.read() is not None
            emulator.disconnect(30.0)
            assert wait_until(lambda: laser.driver.error is not None and laser.stale, 5.0)
            with pytest.raises(DeviceError, match=r"^no laser scan for \d+\.\d s: "):
                laser.read()
    finally:
        laser.close()


def test_a_missing_device_is_warned_about_once_then_once_a_minute(
    caplog: pytest.LogCaptureFixture,
) -> None:
    now = [0.0]
    log = logging.getLogger("test.lms200.complaints")
    complaints = Complaints(log, "LMS200 on /dev/ttyUSB9", clock=lambda: now[0])
    with caplog.at_level(logging.INFO, logger=log.name):
        for _ in range(31):  # a minute of retries every 2 s
            complaints.failed("cannot open LMS200 port /dev/ttyUSB9: No such file or directory")
            now[0] += 2.0
        complaints.failed("cannot open LMS200 port /dev/ttyUSB9: Permission denied")
        complaints.recovered("running")
    messages = [(r.levelno, r.getMessage()) for r in caplog.records]
    assert messages == [
        (
            logging.WARNING,
            "LMS200 on /dev/ttyUSB9 unavailable: cannot open LMS200 port "
            "/dev/ttyUSB9: No such file or directory (retrying)",
        ),
        (
            logging.WARNING,
            "LMS200 on /dev/ttyUSB9 still unavailable after 30 more attempts: "
            "cannot open LMS200 port /dev/ttyUSB9: No such file or directory",
        ),
        (
            logging.WARNING,
            "LMS200 on /dev/ttyUSB9 unavailable: cannot open LMS200 port "
            "/dev/ttyUSB9: Permission denied (retrying)",
        ),
        (logging.INFO, "LMS200 on /dev/ttyUSB9 running"),
    ]


def test_the_driver_warns_once_about_a_missing_port(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    link = tmp_path / "ttyUSB9"
    with caplog.at_level(logging.WARNING, logger="server.lms200.driver"):
        driver = LMS200Driver(str(link), reconnect_max_s=0.05).start(wait=False)
        try:
            time.sleep(1.0)  # some twenty attempts at the back-off's 50 ms
            assert driver.stats()["last_error"] is not None
        finally:
            driver.close()
    warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]
    assert warnings[0].getMessage() == (
        f"LMS200 on {link} unavailable: cannot open LMS200 port {link}: "
        "No such file or directory (retrying)"
    )
