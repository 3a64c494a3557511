"""The driver against the emulator over real ptys through pyserial (and loop://)."""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

import pytest

from protocol.lms200.reader import StreamReader
from protocol.lms200.replies import ModeReply, Refused
from protocol.lms200.telegram import ACK, HOST_ADDRESS, NAK, OperatingMode, Telegram, Variant
from server.errors import DeviceError, DeviceTimeoutError, SourceSpecError
from server.lms200.config import LMS200Config
from server.lms200.driver import LMS200Driver
from server.lms200.emulator import LMS200Emulator
from server.lms200.line import LMS200PortError
from server.lms200.scanner import Faults, room_scan
from server.lms200.source import LMS200Laser
from tests.conftest import wait_until

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def link(tmp_path: Path) -> Path:
    return tmp_path / "lms200"


def test_poll_mode(link: Path) -> None:
    with LMS200Emulator(link=link, baud=38400) as emulator:
        with LMS200Driver(f"{link}?baud=38400&mode=poll") as driver:
            reading = driver.wait_for_scan(3.0)
            assert reading is not None
            assert reading.laser == room_scan()
            assert wait_until(lambda: driver.stats()["scans"] >= 3)
            status = driver.status()
            assert status.baud == 38400
            assert status.operating_mode == OperatingMode.ON_REQUEST
            assert status.variant == Variant(180, 100)
            stats = driver.stats()
            assert stats["connected"] and not stats["stale"]
            assert stats["dropped_frames"] == 0
            assert driver.age_ms() is not None
        assert emulator.mode is OperatingMode.ON_REQUEST
        assert emulator.stats()["scans_out"] >= 3


def test_continuous_mode_across_a_baud_switch(link: Path) -> None:
    with LMS200Emulator(link=link, baud=9600) as emulator:
        driver = LMS200Driver(f"{link}?target_baud=500000&mode=continuous").start()
        try:
            assert emulator.baud == 500000
            assert emulator.mode is OperatingMode.CONTINUOUS
            assert driver.stats()["baud"] == 500000
            first = driver.wait_for_scan(2.0)
            assert first is not None
            assert wait_until(lambda: driver.stats()["scans"] >= 20, 2.0)
            assert driver.status().baud == 500000
        finally:
            driver.close()
        driver.close()  # idempotent
        assert emulator.baud == 9600
        assert emulator.mode is OperatingMode.ON_REQUEST


def test_finds_a_scanner_streaming_at_another_rate(link: Path) -> None:
    with LMS200Emulator(link=link, baud=38400, mode=OperatingMode.CONTINUOUS) as emulator:
        with LMS200Driver(f"{link}?baud=9600&mode=poll") as driver:
            assert driver.stats()["baud"] == 38400
            assert driver.wait_for_scan(2.0) is not None
        assert emulator.stats()["rx_wrong_rate"] > 0
        assert emulator.mode is OperatingMode.ON_REQUEST
        assert emulator.baud == 38400  # not changed by the driver, so left alone


@pytest.mark.slow
@pytest.mark.parametrize(
    ("faults", "counter"),
    [
        (Faults(garbage_rate=0.5, seed=1), "garbage_bytes"),
        (Faults(corrupt_rate=0.3, seed=2), "bad_crc"),
        (Faults(drop_rate=0.3, seed=3), "dropped_frames"),
    ],
    ids=["garbage", "corrupt", "drop"],
)
@pytest.mark.parametrize("mode", ["continuous", "poll"])
def test_keeps_delivering_through_faults(
    link: Path, faults: Faults, counter: str, mode: str
) -> None:
    with LMS200Emulator(link=link, baud=500000, faults=faults) as emulator:
        with LMS200Driver(f"{link}?baud=500000&mode={mode}") as driver:
            assert wait_until(lambda: driver.stats()["scans"] >= 25, 5.0), driver.stats()
            assert wait_until(lambda: driver.stats()[counter] > 0, 3.0), driver.stats()
        injected = emulator.stats()
        assert (injected["garbage_bursts"] + injected["corrupted"] + injected["dropped"]) > 0


def test_reconnects_after_the_device_disappears_and_returns(link: Path) -> None:
    with LMS200Emulator(link=link, baud=38400) as emulator:
        with LMS200Driver(f"{link}?baud=38400&mode=continuous&max_age_ms=300") as driver:
            assert driver.wait_for_scan(2.0) is not None
            emulator.disconnect(0.5)
            assert wait_until(lambda: not driver.connected, 2.0)
            assert wait_until(lambda: driver.stale, 2.0)
            assert wait_until(lambda: driver.connected, 5.0), driver.stats()
            before = driver.stats()["scans"]
            assert wait_until(lambda: driver.stats()["scans"] > before + 2, 3.0)
            stats = driver.stats()
            assert stats["reconnects"] >= 1
            assert "lost" in str(stats["last_error"]) or "open" in str(stats["last_error"])
            assert not driver.stale


def test_reconnects_to_a_power_cycled_scanner(link: Path) -> None:
    with LMS200Emulator(link=link, power_cycle_on_return=True) as emulator:
        with LMS200Driver(f"{link}?target_baud=38400&mode=continuous") as driver:
            assert emulator.baud == 38400
            emulator.disconnect(0.3)
            assert wait_until(lambda: driver.stats()["reconnects"] >= 1, 5.0)
            assert wait_until(lambda: driver.connected, 5.0), driver.stats()
            before = driver.stats()["scans"]
            assert wait_until(lambda: driver.stats()["scans"] > before, 3.0)
            # It came back at 9600 in request mode; the driver found it and set it up again.
            assert emulator.baud == 38400
            assert emulator.mode is OperatingMode.CONTINUOUS
        assert emulator.baud == 9600


def test_periodic_disconnect_fault(link: Path) -> None:
    faults = Faults(disconnect_every_s=1.0, disconnect_for_s=0.2)
    with LMS200Emulator(link=link, baud=500000, faults=faults) as emulator:
        with LMS200Driver(f"{link}?baud=500000&mode=continuous") as driver:
            assert wait_until(lambda: driver.stats()["reconnects"] >= 1, 5.0)
            before = driver.stats()["scans"]
            assert wait_until(lambda: driver.stats()["scans"] > before + 10, 3.0)
        assert emulator.stats()["disconnects"] >= 1


def test_loop_url_times_out_naming_the_command() -> None:
    # loop:// echoes the host's own requests: nothing ever answers.
    # (The module's timeout bounds the wait: a wall-clock bound here failed on a loaded machine.)
    driver = LMS200Driver("loop://?mode=poll", ack_timeout_s=0.05)
    with pytest.raises(DeviceTimeoutError, match=r"stop continuous output \(0x20 0x25\)"):
        driver.start()
    assert driver.stats()["timeouts"] >= 4  # one attempt at each rate of the search
    driver.close()


def test_missing_port_is_a_port_error(tmp_path: Path) -> None:
    with pytest.raises(LMS200PortError, match="cannot open"):
        LMS200Driver(str(tmp_path / "nothing")).start()


class _ScriptedScanner:
    """A hand-driven peer: NAKs each request's first sending, refuses the variant."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.seen: list[tuple[float, Telegram]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lms200-test-peer")
        self._thread.start()

    def _run(self) -> None:
        reader = StreamReader(address=HOST_ADDRESS)
        os.set_blocking(self.master, False)
        while not self._stop.wait(0.002):
            try:
                data = os.read(self.master, 1024)
            except BlockingIOError:
                continue
            for event in reader.feed(data):
                if not isinstance(event, Telegram):
                    continue
                first = all(seen != event for _, seen in self.seen)
                self.seen.append((time.monotonic(), event))
                if first:
                    os.write(self.master, bytes((NAK,)))
                elif event.command == 0x3B:
                    os.write(self.master, bytes((ACK,)) + Refused(b"\x3b").to_telegram().build())
                else:
                    os.write(self.master, bytes((ACK,)) + ModeReply().to_telegram().build())

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        os.close(self.master)
        os.close(self.slave)


def test_resends_after_nak_and_reports_a_refusal() -> None:
    peer = _ScriptedScanner()
    try:
        driver = LMS200Driver(peer.path, mode="poll")
        with pytest.raises(DeviceError, match=r"refused variant switch \(0x3B"):
            driver.start()
        driver.close()
        stops = [stamp for stamp, t in peer.seen if t.command == 0x20]
        assert len(stops) >= 2
        assert stops[1] - stops[0] >= 0.03
    finally:
        peer.close()


def test_config_from_url_keeps_foreign_query_keys() -> None:
    config = LMS200Config.from_url(
        "socket://host:4001?logging=debug&baud=38400&target_baud=500000&variant=100,50",
        mode="poll",
    )
    assert config.url == "socket://host:4001?logging=debug"
    assert (config.baud, config.target_baud, config.mode) == (38400, 500000, "poll")
    assert config.variant == Variant(100, 50)
    with pytest.raises(SourceSpecError, match="baud=1234"):
        LMS200Config.from_url("/dev/ttyUSB0?baud=1234")
    with pytest.raises(SourceSpecError, match="mode='fast'"):
        LMS200Config.from_url("/dev/ttyUSB0?mode=fast")
    with pytest.raises(SourceSpecError, match="illegal LMS200 option"):
        LMS200Config.from_url("/dev/ttyUSB0?variant=wide")


def test_laser_source_from_spec(link: Path) -> None:
    with pytest.raises(SourceSpecError, match="expected lms200:"):
        LMS200Laser.from_spec("sim")
    # Nothing there yet: the source starts, says why it has no scan, and keeps trying.
    laser = LMS200Laser.from_spec(f"lms200:{link}?baud=38400&mode=continuous")
    try:
        assert laser.age_ms() is None
        assert laser.stale
        assert wait_until(lambda: laser.stats()["last_error"] is not None, 2.0)
        with pytest.raises(
            DeviceError,
            match=f"^no laser scan yet: cannot open LMS200 port {link}: No such file or directory$",
        ):
            laser.read()
        with LMS200Emulator(link=link, baud=38400):
            assert wait_until(lambda: laser.driver.latest() is not None, 6.0), laser.stats()
            reading = laser.read()
            assert reading is not None and reading.laser == room_scan()
            assert not laser.stale
            assert laser.age_ms() is not None
            assert laser.stats()["scans"] >= 1
            laser.close()
    finally:
        laser.close()
