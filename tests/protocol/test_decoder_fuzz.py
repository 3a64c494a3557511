"""Decoding fuzz: whatever bytes arrive, the codec raises only the project's errors."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.errors import ProtocolError
from protocol.headers import (
    LASER_SAMPLES,
    LaserData,
    Odometry,
    parse_data_header,
    parse_server_header,
)
from protocol.lms200.reader import StreamReader
from protocol.lms200.replies import (
    MeasuredValues,
    ModeReply,
    Refused,
    StatusReply,
    Units,
    VariantReply,
)
from protocol.lms200.telegram import Reply, Telegram
from protocol.reply import ReplyReader, build_morduc_reply, parse_reply
from protocol.resources import all_resources, parse_resource

JPEG = b"\xff\xd8\xff\xe0" + bytes(range(200)) + b"\xff\xd9"
VALID = build_morduc_reply(
    parse_resource("/datilaserandimg.fow.jpg"),
    JPEG,
    Odometry(123, 10.0, 20.0, 30.0, 0, 500),
    LaserData(tuple(500 + i for i in range(LASER_SAMPLES))),
)
SCAN = MeasuredValues.from_laser_data(LaserData((1234,) * LASER_SAMPLES), units=Units.MM)
SCAN_FRAME = SCAN.to_telegram().build()


def mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    out = bytearray(data)
    for position, value in edits:
        out[position % len(out)] = value
    return bytes(out[:cut] if cut is not None else out)


def decode_everything(raw: bytes) -> None:
    reply = parse_reply(raw)
    _ = reply.odometry, reply.laser, reply.stereo_laser, reply.image, reply.text
    for resource in all_resources()[::5]:
        try:
            reply.check(resource)
        except ProtocolError:
            pass


edits = st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=6)
cuts = st.none() | st.integers(0, len(VALID))


DECODERS: dict[int, Callable[[Telegram], object]] = {
    Reply.MODE: ModeReply.from_telegram,
    Reply.VALUES: MeasuredValues.from_telegram,
    Reply.STATUS: StatusReply.from_telegram,
    Reply.VARIANT: VariantReply.from_telegram,
    Reply.REFUSED: Refused.from_telegram,
}


def decode(telegram: Telegram) -> object:
    """The reply model of ``telegram`` by its code (``None`` for a code no reply has)."""
    decoder = DECODERS.get(telegram.command)
    return None if decoder is None else decoder(telegram)


@pytest.mark.slow
@settings(max_examples=300)
@given(edits, cuts)
def test_mutated_replies_raise_only_protocol_errors(
    changes: list[tuple[int, int]], cut: int | None
) -> None:
    try:
        decode_everything(mutate(VALID, changes, cut))
    except ProtocolError:
        pass


@settings(max_examples=300)
@given(st.binary(max_size=400), st.integers(1, 64))
def test_random_bytes_fed_in_pieces(data: bytes, piece: int) -> None:
    reader = ReplyReader()
    try:
        for i in range(0, len(data), piece):
            reader.feed(data[i : i + piece])
            while reader.next_reply() is not None:
                pass
        reader.feed_eof()
        reader.next_reply()
    except ProtocolError:
        pass


@given(st.text(max_size=300))
def test_header_text_raises_only_protocol_errors(text: str) -> None:
    for parse in (parse_server_header, parse_data_header):
        try:
            parse(text)
        except ProtocolError:
            pass


@pytest.mark.slow
@settings(max_examples=300)
@given(edits, st.none() | st.integers(0, len(SCAN_FRAME)))
def test_mutated_telegrams_raise_only_protocol_errors(
    changes: list[tuple[int, int]], cut: int | None
) -> None:
    raw = mutate(SCAN_FRAME, changes, cut)
    try:
        decode(Telegram.parse(raw))
    except ProtocolError:
        pass
    StreamReader().feed(raw)  # a stream reader drops what it cannot frame, never raises


@settings(max_examples=300)
@given(st.sampled_from(list(Reply)), st.binary(max_size=900), st.integers(0, 255))
def test_any_reply_body_raises_only_protocol_errors(code: Reply, data: bytes, status: int) -> None:
    try:
        telegram = Telegram(int(code), data, 0x80, status)
        decoded = decode(telegram)
        if isinstance(decoded, MeasuredValues):
            decoded.to_laser_data()
    except ProtocolError:
        pass


@given(st.binary(max_size=1500))
def test_stream_reader_never_raises(noise: bytes) -> None:
    reader = StreamReader()
    for event in reader.feed(noise):
        try:
            if isinstance(event, Telegram):
                decode(event)
        except ProtocolError:
            pass
