"""The scanner model on its own: no pty, no thread, the time a fake clock's."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.lms200.reader import StreamReader
from protocol.lms200.replies import (
    MeasuredValues,
    ModeReply,
    ModeResult,
    Refused,
    StatusReply,
    Units,
    VariantReply,
)
from protocol.lms200.telegram import (
    ACK,
    LMS_ADDRESS,
    MAX_LENGTH,
    MIRROR_PERIOD_S,
    NAK,
    PASSWORD,
    Command,
    OperatingMode,
    Reply,
    Telegram,
    Variant,
    baud_request,
    mode_request,
    status_request,
    values_request,
    variant_request,
    wire_time_s,
)
from server.lms200.scanner import DAZZLE, PACING_QUANTUM_S, Faults, ScannerModel, room_scan

_STEP_S = 0.001


class Line:
    """Drives a model as the emulator's thread does, on a fake clock that steps 1 ms."""

    def __init__(self, model: ScannerModel, now: float = 0.0) -> None:
        self.model = model
        self.now = now
        self.sent: list[tuple[float, bytes]] = []

    def host_sends(self, data: Telegram | bytes) -> None:
        self.model.receive(data.build() if isinstance(data, Telegram) else data, self.now)

    def run(self, seconds: float) -> bytes:
        """Let ``seconds`` pass; the bytes the scanner put on the line meanwhile."""
        start, out = self.now, bytearray()
        for tick in range(round(seconds / _STEP_S)):
            self.now = start + tick * _STEP_S
            self.model.poll(self.now)
            if chunk := _release(self.model, self.now):
                self.sent.append((self.now, chunk))
                out += chunk
        self.now = start + seconds
        return bytes(out)

    def answer(self, request: Telegram, seconds: float = 0.5) -> bytes:
        """What the scanner sends within ``seconds`` of ``request``."""
        self.host_sends(request)
        return self.run(seconds)


def _release(model: ScannerModel, now: float) -> bytes:
    """Everything the model lets onto the line at ``now``, written."""
    out = bytearray()
    while chunk := model.outgoing(now):
        model.wrote(len(chunk))
        out += chunk
    return bytes(out)


def _replies(data: bytes) -> list[Telegram]:
    return [e for e in StreamReader(LMS_ADDRESS).feed(data) if isinstance(e, Telegram)]


def _answer(model: ScannerModel, request: Telegram) -> bytes:
    return Line(model).answer(request)


def _scan_frame() -> bytes:
    values = MeasuredValues.from_laser_data(room_scan(), Variant(), Units.MM)
    return values.to_telegram().build()


# --- every request kind ------------------------------------------------------------------


def test_a_poll_is_acknowledged_then_answered_with_the_scan() -> None:
    model = ScannerModel(baud=38400)
    assert _answer(model, values_request()) == bytes((ACK,)) + _scan_frame()
    assert model.stats()["scans_out"] == 1
    assert model.stats()["acks"] == 1


def test_status_reports_mode_variant_rate_and_revolutions_since_power_on() -> None:
    model = ScannerModel(baud=19200, powered_on=10.0)
    line = Line(model, now=10.0 + 100 * MIRROR_PERIOD_S + 0.001)
    line.host_sends(status_request())
    status = StatusReply(
        operating_mode=OperatingMode.ON_REQUEST,
        variant=Variant(),
        units=Units.MM,
        baud=19200,
        motor_revolutions=100,
    )
    assert line.run(0.1) == bytes((ACK,)) + status.to_telegram().build()


def test_a_variant_switch_is_confirmed_and_shapes_the_next_scans() -> None:
    model = ScannerModel(baud=500000)
    line = Line(model)
    answer = line.answer(variant_request(Variant(100, 50)))
    assert answer == bytes((ACK,)) + VariantReply(True, Variant(100, 50)).to_telegram().build()
    assert model.variant == Variant(100, 50)
    (scan,) = _replies(line.answer(values_request()))
    assert len(MeasuredValues.from_telegram(scan).samples_mm()) == Variant(100, 50).count


def test_a_variant_the_scanner_lacks_is_declined_keeping_the_old_one() -> None:
    model = ScannerModel(baud=38400)
    wrong = Telegram(Command.VARIANT, bytes((90, 0, 100, 0)))
    answer = _answer(model, wrong)
    assert answer == bytes((ACK,)) + VariantReply(False, Variant()).to_telegram().build()
    assert model.variant == Variant()


def test_mode_switches_and_the_installation_password() -> None:
    model = ScannerModel(baud=38400)
    line = Line(model)
    wrong = Telegram(Command.MODE, bytes((OperatingMode.INSTALLATION,)) + PASSWORD.lower())
    refusal = ModeReply(ModeResult.WRONG_PASSWORD).to_telegram().build()
    assert line.answer(wrong) == bytes((ACK,)) + refusal
    assert model.mode is OperatingMode.ON_REQUEST
    done = bytes((ACK,)) + ModeReply().to_telegram().build()
    assert line.answer(mode_request(OperatingMode.INSTALLATION)) == done
    assert model.mode is OperatingMode.INSTALLATION
    assert line.answer(mode_request(OperatingMode.ON_REQUEST)) == done
    assert model.mode is OperatingMode.ON_REQUEST
    assert model.stats()["refused"] == 0


@pytest.mark.parametrize(
    ("request_", "refused_code"),
    [
        (Telegram(Command.MODE, b"\x99"), 0x99),
        (Telegram(Command.MODE, b"\x24\x00"), 0x24),
        (Telegram(Command.MODE), Command.MODE),
        (Telegram(Command.REQUEST_VALUES, b"\x02"), Command.REQUEST_VALUES),
        (Telegram(Command.STATUS, b"\x00"), Command.STATUS),
        (Telegram(Command.VARIANT, b"\xb4\x00"), Command.VARIANT),
        (Telegram(0x10), 0x10),
    ],
)
def test_requests_it_will_not_do_are_acknowledged_then_refused(
    request_: Telegram, refused_code: int
) -> None:
    model = ScannerModel(baud=38400)
    refusal = Refused(bytes((refused_code,))).to_telegram().build()
    assert _answer(model, request_) == bytes((ACK,)) + refusal
    assert model.stats()["refused"] == 1
    assert model.mode is OperatingMode.ON_REQUEST


def test_a_request_with_a_bad_crc_gets_a_nak_and_nothing_else() -> None:
    model = ScannerModel(baud=38400)
    frame = bytearray(status_request().build())
    frame[-1] ^= 0x01
    line = Line(model)
    line.host_sends(bytes(frame))
    assert line.run(0.1) == bytes((NAK,))
    assert model.stats()["naks"] == 1
    assert model.stats()["bad_crc_in"] == 1


def test_a_request_split_anywhere_is_answered_once_whole() -> None:
    frame = status_request().build()
    for cut in range(1, len(frame)):
        model = ScannerModel(baud=38400)
        line = Line(model)
        line.host_sends(frame[:cut])
        assert line.run(0.1) == b""
        line.host_sends(frame[cut:])
        assert [t.command for t in _replies(line.run(0.1))] == [Reply.STATUS]


# --- the line rate ------------------------------------------------------------------------


def test_output_is_paced_at_the_line_rate() -> None:
    model = ScannerModel(baud=9600)
    line = Line(model)
    line.host_sends(values_request())
    data = line.run(1.0)
    assert data == bytes((ACK,)) + _scan_frame()
    last_at, last_chunk = line.sent[-1]
    on_the_wire = wire_time_s(len(data) - len(last_chunk), 9600)
    assert on_the_wire - PACING_QUANTUM_S <= last_at <= on_the_wire + PACING_QUANTUM_S + _STEP_S


def test_a_rate_switch_takes_effect_only_after_its_ack_and_reply_have_left() -> None:
    model = ScannerModel(baud=9600)
    model.receive(baud_request(38400).build(), 0.0)
    answer = bytes((ACK,)) + ModeReply().to_telegram().build()
    assert _release(model, 0.0) == answer[: int(PACING_QUANTUM_S * 9600 / 10)]
    written = bytearray(answer[: int(PACING_QUANTUM_S * 9600 / 10)])
    switched: tuple[float, bytes] | None = None
    for tick in range(1, 100):
        now = tick * 0.0005
        while chunk := model.outgoing(now):
            assert model.baud == 9600
            model.wrote(len(chunk))
            written += chunk
        if model.baud == 38400 and switched is None:
            switched = (now, bytes(written))
    assert switched is not None
    assert written == switched[1] == answer
    assert switched[0] == pytest.approx(
        wire_time_s(len(answer), 9600) - PACING_QUANTUM_S, abs=0.0005
    )
    model.receive(status_request().build(), 1.0)
    assert len(_release(model, 1.0)) == int(PACING_QUANTUM_S * 38400 / 10)


def test_a_rate_switch_lost_with_the_line_never_happens() -> None:
    model = ScannerModel(baud=9600)
    model.receive(baud_request(500000).build(), 0.0)
    model.new_line()
    assert Line(model).run(0.5) == b""
    assert model.baud == 9600


def test_a_new_line_forgets_half_a_request() -> None:
    model = ScannerModel(baud=38400)
    frame = status_request().build()
    model.receive(frame[:3], 0.0)
    model.new_line()
    model.receive(frame[3:], 0.0)
    assert Line(model).run(0.1) == b""


def test_power_cycle_returns_to_9600_on_request() -> None:
    model = ScannerModel(baud=38400, mode=OperatingMode.CONTINUOUS)
    model.power_cycle()
    assert (model.baud, model.mode) == (9600, OperatingMode.ON_REQUEST)
    assert model.due() is None


def test_wrote_more_than_offered_is_a_clear_error() -> None:
    model = ScannerModel()
    with pytest.raises(ValueError, match="wrote 1 bytes"):
        model.wrote(1)


# --- the continuous stream ----------------------------------------------------------------


@pytest.mark.parametrize("baud", [500000, 38400])
def test_continuous_output_keeps_the_mirror_cadence_or_the_line_s(baud: int) -> None:
    model = ScannerModel(baud=baud)
    line = Line(model)
    line.host_sends(mode_request(OperatingMode.CONTINUOUS))
    replies = _replies(line.run(2.0))
    assert replies[0] == ModeReply().to_telegram()
    scans = [t for t in replies if t.command == Reply.VALUES]
    assert all(scan.build() == _scan_frame() for scan in scans)
    line_limit = 1 / wire_time_s(len(_scan_frame()), baud)
    expected = 2.0 * min(1 / MIRROR_PERIOD_S, line_limit)
    assert expected - 2 <= len(scans) <= expected + 1
    assert model.due() is not None


def test_continuous_output_queues_no_backlog_and_stops_on_request() -> None:
    model = ScannerModel(baud=38400, mode=OperatingMode.CONTINUOUS)
    line = Line(model)
    assert len(_replies(line.run(1.0))) >= 9
    line.host_sends(mode_request(OperatingMode.ON_REQUEST))
    # The scan on the line finishes, then the ACK and the reply: nothing waits behind them.
    last = _replies(line.run(wire_time_s(len(_scan_frame()) + 16, 38400) + 0.01))[-1]
    assert last == ModeReply().to_telegram()
    assert line.run(0.5) == b""
    assert model.due() is None


# --- the faults ---------------------------------------------------------------------------


def _faulty_answer(faults: Faults, seed: int = 1) -> tuple[bytes, ScannerModel]:
    model = ScannerModel(baud=500000, faults=faults, rng=random.Random(seed))
    return _answer(model, values_request()), model


def test_garbage_comes_before_the_telegram() -> None:
    data, model = _faulty_answer(Faults(garbage_rate=1.0))
    clean = bytes((ACK,)) + _scan_frame()
    assert data.startswith(bytes((ACK,))) and data.endswith(_scan_frame())
    assert len(clean) + 1 <= len(data) <= len(clean) + 32
    assert model.stats()["garbage_bursts"] == 1


def test_a_corrupted_crc_is_one_bit_of_its_last_two_bytes() -> None:
    data, model = _faulty_answer(Faults(corrupt_rate=1.0))
    clean = bytes((ACK,)) + _scan_frame()
    assert len(data) == len(clean) and data[:-2] == clean[:-2]
    flipped = int.from_bytes(data[-2:]) ^ int.from_bytes(clean[-2:])
    assert flipped.bit_count() == 1
    reader = StreamReader(LMS_ADDRESS)
    assert [e for e in reader.feed(data) if isinstance(e, Telegram)] == []
    assert reader.bad_crc == 1
    assert model.stats()["corrupted"] == 1


def test_a_dropped_byte_leaves_no_readable_reply() -> None:
    data, model = _faulty_answer(Faults(drop_rate=1.0))
    assert len(data) == len(_scan_frame())
    assert _replies(data) == []
    assert model.stats()["dropped"] == 1


def test_a_delayed_scan_waits_but_its_ack_does_not() -> None:
    model = ScannerModel(baud=500000, faults=Faults(delay_ms=200))
    line = Line(model)
    line.host_sends(values_request())
    data = line.run(0.5)
    assert data == bytes((ACK,)) + _scan_frame()
    assert line.sent[0] == (0.0, bytes((ACK,)))
    assert 0.2 <= line.sent[1][0] <= 0.2 + 2 * _STEP_S
    assert model.stats()["delayed_scans"] == 1


def test_every_value_can_be_an_error_code() -> None:
    data, model = _faulty_answer(Faults(error_rate=1.0))
    (scan,) = _replies(data)
    assert set(MeasuredValues.from_telegram(scan).to_laser_data().samples) == {DAZZLE}
    assert model.stats()["error_values"] == len(room_scan().samples)


def test_faults_come_from_the_generator_given() -> None:
    faults = Faults(error_rate=0.3, error_code=8189, garbage_rate=0.5, corrupt_rate=0.5)
    runs = [_faulty_answer(faults, seed)[0] for seed in (7, 7, 8)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    _, model = _faulty_answer(faults, 7)
    assert 0 < model.stats()["error_values"] < len(room_scan().samples)


# --- whatever the host sends --------------------------------------------------------------


def _drain(model: ScannerModel, now: float) -> bytes:
    out = bytearray()
    for tick in range(2000):
        out += _release(model, now + tick * _STEP_S)
        if model.due() is None:
            break
    return bytes(out)


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(
    noise=st.lists(st.binary(max_size=64), max_size=12),
    now=st.floats(min_value=0, max_value=1e6, allow_nan=False),
)
def test_noise_never_raises_and_a_request_after_it_is_still_answered(
    noise: list[bytes], now: float
) -> None:
    model = ScannerModel(baud=500000)
    for chunk in noise:
        model.receive(chunk, now)
    _drain(model, now)
    # The host resends until answered; enough copies cover a frame start the noise left open.
    request = status_request().build()
    copies = (MAX_LENGTH + 6) // len(request) + 2
    for _ in range(copies):
        model.receive(request, now)
    assert Reply.STATUS in [t.command for t in _replies(_drain(model, now))]


@settings(max_examples=150, deadline=None)
@given(command=st.integers(0, 0x7F), data=st.binary(max_size=16))
def test_any_request_gets_an_ack_and_exactly_one_reply(command: int, data: bytes) -> None:
    model = ScannerModel(baud=500000)
    model.receive(Telegram(command, data).build(), 0.0)
    answer = _drain(model, 0.0)
    assert answer[0] == ACK
    (reply,) = _replies(answer[1:])
    assert reply.command in (command | 0x80, Reply.REFUSED)
