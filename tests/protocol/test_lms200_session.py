"""The host's sans-IO LMS200 session: one exchange's outcomes and the scans' stamps, no port."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import TelegramError
from protocol.headers import LaserData
from protocol.lms200.replies import MeasuredValues, ModeReply
from protocol.lms200.session import HostSession, Outcome
from protocol.lms200.telegram import ACK, NAK, Reply, Variant, status_request, values_request

BAUD = 38400
# No ACK, NAK or STX inside (B8 0B each value), so that a damaged copy reads as plain garbage.
SCAN = MeasuredValues.from_laser_data(LaserData((3000,) * 181)).to_telegram()
SCAN_FRAME = SCAN.build()
SCAN_LASER = MeasuredValues.from_telegram(SCAN).to_laser_data()


def _polling(session: HostSession, now: float = 0.0) -> bytes:
    return session.send(values_request(), Reply.VALUES, now, ack_timeout_s=0.1, reply_timeout_s=0.5)


def test_a_reply_after_the_ack_ends_the_exchange() -> None:
    session = HostSession(baud=BAUD)
    assert _polling(session) == values_request().build()
    assert not session.acked
    assert session.outcome(0.05) is None
    session.receive(bytes((ACK,)), 0.08)
    assert session.acked
    assert session.deadline() == pytest.approx(0.58)  # the ACK gave the reply its own time
    assert session.outcome(0.3) is None
    scans = session.receive(SCAN_FRAME, 0.2)
    assert session.outcome(0.2) is Outcome.REPLY
    assert [scan.laser for scan in scans] == [SCAN_LASER]
    assert session.finish() == SCAN
    assert session.deadline() is None and session.reply is None
    with pytest.raises(TelegramError, match="no LMS200 command in flight"):
        session.outcome(0.3)


def test_no_ack_in_time_or_no_reply_after_it_times_out() -> None:
    session = HostSession(baud=BAUD)
    _polling(session)
    assert session.outcome(0.099) is None
    assert session.outcome(0.1) is Outcome.TIMEOUT
    session.finish()
    _polling(session, now=1.0)
    session.receive(bytes((ACK,)), 1.01)
    assert session.outcome(1.5) is None
    assert session.outcome(1.51) is Outcome.TIMEOUT


def test_a_nak_asks_for_the_request_again() -> None:
    session = HostSession(baud=BAUD)
    session.send(status_request(), Reply.STATUS, 0.0, ack_timeout_s=0.1, reply_timeout_s=0.5)
    session.receive(bytes((NAK,)), 0.01)
    assert session.outcome(0.01) is Outcome.NAK


def test_a_damaged_frame_after_a_polls_ack_is_its_scan_lost() -> None:
    session = HostSession(baud=BAUD)
    _polling(session)
    session.receive(bytes((ACK,)), 0.01)
    damaged = bytearray(SCAN_FRAME)
    damaged[-1] ^= 0xFF
    assert session.receive(bytes(damaged), 0.1) == []
    assert session.outcome(0.1) is Outcome.DAMAGED  # at once, not at the reply timeout
    assert session.stats()["bad_crc"] == 1


def test_replies_of_another_code_are_not_the_answer() -> None:
    session = HostSession(baud=BAUD)
    session.send(status_request(), Reply.STATUS, 0.0, ack_timeout_s=0.1, reply_timeout_s=0.5)
    session.receive(bytes((ACK,)) + ModeReply().to_telegram().build(), 0.01)
    assert session.outcome(0.02) is None
    assert session.reply is None


@given(st.integers(1, len(SCAN_FRAME) - 1), st.floats(0.0, 0.05))
def test_a_scan_is_stamped_when_its_first_byte_arrived(cut: int, gap_s: float) -> None:
    session = HostSession(baud=BAUD)
    first_end = 10.0
    assert session.receive(SCAN_FRAME[:cut], first_end) == []
    [scan] = session.receive(SCAN_FRAME[cut:], first_end + gap_s + 0.001)
    last = first_end + gap_s + 0.001
    # No later than the first chunk allows, nor than the whole frame's line time before the last.
    expected = min(first_end - cut * 10 / BAUD, last - len(SCAN_FRAME) * 10 / BAUD)
    assert scan.measured == pytest.approx(expected)
    assert scan.values == MeasuredValues.from_telegram(SCAN)
    assert session.streaming(first_end + 0.1) and not session.streaming(first_end + 1.0)


def test_a_scan_that_does_not_fit_the_variant_is_counted_not_delivered() -> None:
    session = HostSession(variant=Variant(100, 100), baud=BAUD)
    assert session.receive(SCAN_FRAME, 1.0) == []
    assert session.stats()["bad_scans"] == 1 and session.stats()["scans"] == 0


def test_a_new_line_forgets_the_half_frame_of_the_old_one() -> None:
    session = HostSession(baud=BAUD)
    session.receive(SCAN_FRAME[:100], 1.0)
    assert session.reader.pending == 100
    session.new_line(500000)
    assert session.reader.pending == 0 and session.baud == 500000
    assert session.receive(SCAN_FRAME[100:], 1.1) == []  # the rest alone is no scan
    [scan] = session.receive(SCAN_FRAME, 2.0)
    assert scan.measured == pytest.approx(2.0 - len(SCAN_FRAME) * 10 / 500000)
