"""The resynchronising stream reader: whole, byte by byte, noisy lines, counters."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.lms200.reader import ACKNOWLEDGED, NOT_ACKNOWLEDGED, StreamReader
from protocol.lms200.replies import ModeReply
from protocol.lms200.telegram import (
    ACK,
    HOST_ADDRESS,
    LMS_ADDRESS,
    NAK,
    STX,
    Telegram,
    values_request,
)

# No STX, ACK or NAK inside, so that the bytes of a rejected frame read as plain garbage.
SCAN = Telegram(
    0xB0, bytes(b for b in range(256) if b not in (2, 6, 0x15)) + bytes(111), LMS_ADDRESS, 0
)
REPLY = ModeReply().to_telegram()


def test_whole_and_byte_by_byte_with_trailing_bytes() -> None:
    stream = bytes((ACK,)) + REPLY.build() + SCAN.build() + bytes((NAK,)) + b"\x02\x80\x10"
    whole = StreamReader()
    assert whole.feed(stream) == [ACKNOWLEDGED, REPLY, SCAN, NOT_ACKNOWLEDGED]
    assert whole.pending == 3
    one = StreamReader()
    events = [event for byte in stream for event in one.feed(bytes((byte,)))]
    assert events == [ACKNOWLEDGED, REPLY, SCAN, NOT_ACKNOWLEDGED]
    assert one.stats() == whole.stats()
    assert whole.stats()["garbage_bytes"] == 0


def test_bad_crc_is_dropped_counted_and_the_next_frame_found() -> None:
    bad = bytearray(SCAN.build())
    bad[-1] ^= 0xFF
    reader = StreamReader()
    assert reader.feed(bytes(bad) + REPLY.build()) == [REPLY]
    assert reader.bad_crc == 1
    assert reader.garbage_bytes == len(bad)


def test_bad_length_and_foreign_address_are_skipped() -> None:
    reader = StreamReader()
    too_long = bytes((STX, LMS_ADDRESS, 0x2D, 0x03))  # LEN 813
    other = values_request().build()  # a host request, address 0x00
    assert reader.feed(too_long + other + REPLY.build()) == [REPLY]
    assert reader.bad_length == 1
    assert reader.garbage_bytes == len(too_long) + len(other)
    host = StreamReader(address=HOST_ADDRESS)
    assert host.feed(other) == [values_request()]


def test_a_frame_hidden_after_a_false_start_is_found() -> None:
    # 02 80 with a plausible LEN and reply code swallows the real frame; the CRC fails and
    # the reader restarts one byte later, inside the swallowed bytes.
    false_start = bytes((STX, LMS_ADDRESS, 0x05, 0x00, 0xA0))
    reader = StreamReader()
    assert reader.feed(false_start + REPLY.build() + SCAN.build()) == [REPLY, SCAN]
    assert reader.bad_crc == 1


def test_reset_drops_a_partial_frame() -> None:
    reader = StreamReader()
    reader.feed(SCAN.build()[:100])
    reader.reset()
    assert reader.pending == 0
    assert reader.feed(REPLY.build()) == [REPLY]
    assert reader.garbage_bytes == 100


_NOISE = st.binary(max_size=64).map(lambda raw: bytes(b for b in raw if b not in (STX, ACK, NAK)))
# A scanner's codes are 0x80 and up (a request's code + 0x80, or 0x90..0x92).
_FRAMES = st.builds(
    lambda command, data, status: Telegram(command, data, LMS_ADDRESS, status),
    st.integers(0x80, 255),
    st.binary(max_size=400),
    st.integers(0, 255),
)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(_NOISE, _FRAMES), max_size=8),
    _NOISE,
    st.integers(1, 97),
)
def test_garbage_interleaved_with_frames_yields_exactly_the_frames(
    pieces: list[tuple[bytes, Telegram]], tail: bytes, chunk: int
) -> None:
    stream = b"".join(noise + telegram.build() for noise, telegram in pieces) + tail
    reader = StreamReader()
    events = []
    for start in range(0, len(stream), chunk):
        events += reader.feed(stream[start : start + chunk])
    assert events == [telegram for _, telegram in pieces]
    assert reader.garbage_bytes == sum(len(noise) for noise, _ in pieces) + len(tail)
    assert reader.rejected == 0


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2000))
def test_never_invents_a_frame(noise: bytes) -> None:
    reader = StreamReader()
    for event in reader.feed(noise):
        # Whatever came out was really in the input, CRC and all.
        assert not isinstance(event, Telegram) or event.build() in noise


def test_a_flood_of_frame_starts_is_skipped_and_the_frame_after_it_found() -> None:
    # STX, address, LEN 812: with a command byte that no scanner sends, rejected at once.
    naive = bytes.fromhex("02802c03") * 500
    # ... and with a reply code after LEN, rejected by its CRC once 818 bytes are in.
    adaptive = bytes.fromhex("02802c03b0") * 400
    for flood, counter in ((naive, "bad_command"), (adaptive, "bad_crc")):
        reader = StreamReader()
        line = flood + bytes(820) + SCAN.build()
        got = [event for i in range(0, len(line), 64) for event in reader.feed(line[i : i + 64])]
        assert [e for e in got if isinstance(e, Telegram)] == [SCAN]
        assert reader.stats()[counter] >= len(flood) // 5
        assert reader.rejected == reader.bad_command + reader.bad_crc + reader.bad_length
