"""The driver's start-up policy and report without a port: the far end is the scanner model."""

from __future__ import annotations

import pytest
import serial

from protocol.lms200.reader import StreamReader
from protocol.lms200.replies import MeasuredValues, ModeReply, ModeResult, VariantReply
from protocol.lms200.telegram import OperatingMode, Reply, Telegram, Variant, wire_time_s
from server.errors import DeviceError, DeviceTimeoutError
from server.lms200.config import LMS200Config
from server.lms200.driver import COUNTERS, driver_stats
from server.lms200.line import reason
from server.lms200.scanner import ScannerModel, room_scan
from server.lms200.startup import (
    MAX_FRAME,
    START_CONTINUOUS,
    STOP_CONTINUOUS,
    Request,
    StartupRetry,
    check_mode,
    check_variant,
    exchange_timeouts,
    rate_search,
    scan_reply_bytes,
    shut_down,
    start_up,
    went_silent,
)


class ModelLine:
    """A :class:`~server.lms200.startup.Line` whose far end is a scanner model, on a fake clock.

    A request sent at another rate than the scanner's is lost (a timeout), as on a real line.
    """

    def __init__(self, model: ScannerModel, baud: int = 9600) -> None:
        self.model = model
        self.baud = baud
        self.variant: Variant | None = None
        self.now = 0.0
        self.sent: list[tuple[str, int]] = []

    def open(self, baud: int) -> None:
        self.baud = baud

    def command(
        self, request: Request, *, retries: int | None = None, abortable: bool = True
    ) -> Telegram:
        self.sent.append((request.name, self.baud))
        received = bytearray()
        if self.baud == self.model.baud:
            self.model.receive(request.telegram.build(), self.now)
            for _ in range(1000):
                self.now += 0.001
                while chunk := self.model.outgoing(self.now):
                    self.model.wrote(len(chunk))
                    received += chunk
        for reply in StreamReader().feed(received):
            if not isinstance(reply, Telegram):
                continue
            if reply.command == Reply.REFUSED:
                raise DeviceError(f"LMS200 refused {request.name} (reply 0x92)")
            if reply.command == request.expect:
                return reply
        raise DeviceTimeoutError(f"LMS200 did not answer {request.name} at {self.baud} baud")

    def use_variant(self, variant: Variant) -> None:
        self.variant = variant


def _config(**options: object) -> LMS200Config:
    return LMS200Config.from_url("loop://", **options)


# --- the start-up and shut-down sequences ------------------------------------------------


def test_start_up_at_the_scanner_s_rate_ends_in_continuous_output() -> None:
    model = ScannerModel(baud=9600)
    line = ModelLine(model, 9600)
    assert start_up(line, _config(variant="100,50")) is None
    names = [name for name, _ in line.sent]
    assert names[0] == STOP_CONTINUOUS.name
    assert names[1].startswith("variant switch (0x3B, 100 deg at 0.5 deg)")
    assert names[2:] == [START_CONTINUOUS.name]
    assert line.variant == model.variant == Variant(100, 50)
    assert model.mode is OperatingMode.CONTINUOUS


def test_start_up_finds_a_scanner_left_at_another_rate_and_switches_to_the_target() -> None:
    model = ScannerModel(baud=38400, mode=OperatingMode.CONTINUOUS)
    line = ModelLine(model, 9600)
    assert start_up(line, _config(target_baud=500000, mode="poll")) == 500000
    assert line.sent[:2] == [(STOP_CONTINUOUS.name, 9600), (STOP_CONTINUOUS.name, 38400)]
    assert line.sent[-1][0].startswith("line rate switch to 500000 baud (0x20 0x48)")
    assert line.baud == model.baud == 500000
    assert model.mode is OperatingMode.ON_REQUEST


def test_no_scanner_at_any_rate_tried_names_them_all() -> None:
    line = ModelLine(ScannerModel(baud=19200), 9600)
    with pytest.raises(DeviceTimeoutError, match=r"at any of 9600, 38400 baud$"):
        start_up(line, _config(detect_baud=False, baud=38400))
    assert [baud for _, baud in line.sent] == [9600, 38400]


def test_shut_down_restores_9600_only_when_asked() -> None:
    model = ScannerModel(baud=38400, mode=OperatingMode.CONTINUOUS)
    line = ModelLine(model, 38400)
    shut_down(line, restore_baud=False)
    assert (model.baud, model.mode) == (38400, OperatingMode.ON_REQUEST)
    shut_down(line, restore_baud=True)
    assert line.baud == model.baud == 9600


def test_a_declined_switch_is_an_error_naming_it() -> None:
    with pytest.raises(DeviceError, match=r"^LMS200 would not start continuous output: LMS_FAULT$"):
        check_mode(ModeReply(ModeResult.LMS_FAULT).to_telegram(), "start continuous output")
    declined = VariantReply(False, Variant(100, 100)).to_telegram()
    with pytest.raises(DeviceError, match=r"refused the variant 180,100 \(it stays at 100,100\)"):
        check_variant(declined, Variant())
    assert check_variant(VariantReply(True, Variant()).to_telegram(), Variant()) == Variant()


# --- rates, timeouts, silence -------------------------------------------------------------


def test_rate_search_tries_the_line_s_rate_fully_then_each_other_once() -> None:
    assert rate_search(9600, _config()) == [(9600, None), (38400, 1), (19200, 1), (500000, 1)]
    assert rate_search(500000, _config(baud=38400, detect_baud=False)) == [
        (500000, None),
        (38400, 1),
    ]
    assert rate_search(9600, _config(detect_baud=False)) == [(9600, None)]


def test_a_streaming_scanner_lengthens_both_waits_by_a_frame_in_the_way() -> None:
    config = _config()
    assert exchange_timeouts(config, 38400, False) == (0.1, 0.3)
    in_the_way = wire_time_s(MAX_FRAME, 38400)
    ack_s, reply_s = exchange_timeouts(config, 38400, True)
    assert ack_s == pytest.approx(0.1 + in_the_way)
    assert reply_s == pytest.approx(0.3 + in_the_way)
    assert exchange_timeouts(config, 500000, False, reply_bytes=372)[1] == pytest.approx(
        0.05 + 2 * wire_time_s(372, 500000)
    )


@pytest.mark.parametrize(("angle", "resolution"), sorted(Variant.VALID))
def test_the_poll_reply_size_is_the_scan_s_on_the_wire(angle: int, resolution: int) -> None:
    variant = Variant(angle, resolution)
    scan = MeasuredValues.from_laser_data(room_scan(), variant).to_telegram()
    assert scan_reply_bytes(variant) == scan.size


def test_silence_counts_from_the_last_scan_or_the_start_of_the_watch() -> None:
    assert not went_silent(now=11.9, since=10.0, last_scan=None, silence_s=2.0)
    assert went_silent(now=12.1, since=10.0, last_scan=None, silence_s=2.0)
    assert went_silent(now=12.1, since=10.0, last_scan=5.0, silence_s=2.0)
    assert not went_silent(now=12.1, since=10.0, last_scan=11.0, silence_s=2.0)


# --- retrying the start-up ----------------------------------------------------------------


def test_the_pause_doubles_up_to_the_maximum_and_a_success_resets_it() -> None:
    retry = StartupRetry(_config(reconnect_min_s=0.1, reconnect_max_s=0.5), fail_fast=False)
    pauses = [retry.failed(no_port=True) for _ in range(5)]
    assert pauses == pytest.approx([0.1, 0.2, 0.4, 0.5, 0.5])
    retry.succeeded()
    assert retry.failed(no_port=False) == pytest.approx(0.1)


def test_a_waiting_start_gives_up_at_a_missing_port_or_after_its_attempts() -> None:
    assert StartupRetry(_config(), fail_fast=True).failed(no_port=True) is None
    retry = StartupRetry(_config(startup_attempts=2), fail_fast=True)
    assert retry.failed(no_port=False) is not None
    assert retry.failed(no_port=False) is None


def test_once_running_the_driver_never_gives_up() -> None:
    retry = StartupRetry(_config(startup_attempts=1), fail_fast=True)
    retry.succeeded()
    assert all(retry.failed(no_port=True) is not None for _ in range(5))


# --- what the driver reports --------------------------------------------------------------


def test_the_reason_is_the_operating_system_s_where_pyserial_wraps_it() -> None:
    try:
        raise serial.SerialException("[Errno 13] could not open port /dev/x") from PermissionError(
            13, "Permission denied"
        )
    except serial.SerialException as err:
        assert reason(err) == "Permission denied"
    assert reason(serial.SerialException("port gone")) == "port gone"


def test_the_stats_sum_the_dropped_frames_and_carry_every_counter() -> None:
    line = {"scans": 4, "bad_crc": 2, "bad_length": 3, "bad_command": 5}
    line |= {"garbage_bytes": 40, "bad_scans": 1}
    counters = dict.fromkeys(COUNTERS, 0) | {"naks": 7}
    stats = driver_stats(
        _config(mode="poll"),
        line,
        counters,
        baud=38400,
        variant=Variant(100, 25),
        connected=True,
        age_ms=12.345,
        stale=False,
        last_error=None,
    )
    assert stats["dropped_frames"] == 10
    assert (stats["variant"], stats["age_ms"], stats["mode"]) == ("100,25", 12.3, "poll")
    assert stats["naks"] == 7
    assert set(COUNTERS) <= set(stats)
