"""The codec bounds what a hostile peer controls: number lengths, body sizes, JPEG sizes,
and the work per received byte."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import protocol.reply as reply_module
from protocol.errors import HeaderError, LaserDataError, ProtocolError, ReplyError
from protocol.headers import LASER_SAMPLES, parse_data_header, parse_server_header
from protocol.jpeg import jpeg_size
from protocol.laserscan import from_json
from protocol.reply import ReplyReader, parse_reply

HUGE = "9" * 5000
"""Past Python's 4,300-digit limit for int(): a plain ValueError if converted unchecked."""


def test_a_huge_tick_count_is_a_header_error() -> None:
    with pytest.raises(HeaderError, match="TickCount has 5000 digits"):
        parse_server_header(f"Morduc/{HUGE}\\0\\0\\0\\0\\300")


@pytest.mark.parametrize("position", [1, 2, 3, 4, 5])
def test_every_server_field_is_bounded(position: int) -> None:
    fields = ["5000", "0", "0", "0", "0", "300"]
    fields[position] = HUGE
    with pytest.raises(HeaderError, match=r"5000 (digits|characters)") as info:
        parse_server_header("Morduc/" + "\\".join(fields))
    assert len(str(info.value)) < 200


def test_a_huge_laser_sample_is_a_laser_data_error() -> None:
    samples = ["100"] * LASER_SAMPLES
    samples[7] = HUGE
    with pytest.raises(LaserDataError, match="laser sample 7 has 5000 digits"):
        parse_data_header("Laser/" + "/".join(samples) + "/")


def test_a_huge_content_length_is_a_reply_error() -> None:
    raw = f"HTTP/1.1 200 OK\r\nContent-Length: {HUGE}\r\n\r\n".encode()
    with pytest.raises(ReplyError, match="illegal Content-Length") as info:
        parse_reply(raw)
    assert len(str(info.value)) < 100


def test_a_huge_number_in_a_laser_scan_is_a_protocol_error() -> None:
    with pytest.raises(ProtocolError, match="laser scan: a number of 5000 characters"):
        from_json('{"ranges": [' + HUGE + "]}")


def test_a_close_delimited_body_is_refused_past_the_limit_before_the_end() -> None:
    reader = ReplyReader(max_body_bytes=1000)
    reader.feed(b"HTTP/1.1 200 OK\r\nContent-Type: image/jpeg\r\n\r\n")
    reader.feed(b"x" * 1000)
    assert reader.next_reply() is None  # at the limit, still waiting for the end
    reader.feed(b"x")
    with pytest.raises(ReplyError, match="without Content-Length exceeds 1000 bytes"):
        reader.next_reply()


def test_a_declared_length_over_the_limit_is_refused_at_once() -> None:
    reader = ReplyReader(max_body_bytes=1000)
    reader.feed(b"HTTP/1.1 200 OK\r\nContent-Length: 10737418240\r\n\r\n")
    with pytest.raises(ReplyError, match="Content-Length 10737418240 exceeds 1000 bytes"):
        reader.next_reply()


def test_the_reader_parses_a_header_once_and_never_rescans(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    parsed: list[bytes] = []
    starts: list[int] = []
    parse_head, find_head_end = reply_module._parse_head, reply_module._find_head_end

    def counting_parse(head: bytes) -> object:
        parsed.append(head)
        return parse_head(head)

    def recording_find(buffer: bytearray, start: int = 0) -> tuple[int, int]:
        starts.append(start)
        return find_head_end(buffer, start)

    monkeypatch.setattr(reply_module, "_parse_head", counting_parse)
    monkeypatch.setattr(reply_module, "_find_head_end", recording_find)
    reader = ReplyReader()
    head = b"HTTP/1.1 200 OK\r\nContent-Type: text/plain\r\n\r\n"
    for byte in head:
        reader.feed(bytes([byte]))
        assert reader.next_reply() is None
    for _ in range(100):  # a close-delimited body in many chunks
        reader.feed(b"no blank line in here " * 10)
        assert reader.next_reply() is None
    reader.feed_eof()
    reply = reader.next_reply()
    assert reply is not None and len(reply.body) == 100 * 220
    assert len(parsed) == 1
    # Each search starts where the last one stopped (less the separator's length).
    assert starts == sorted(starts) and starts[-1] >= len(head) - 4 - 3


def _jpeg(width: int, height: int, progressive: bool = False) -> bytes:
    image = np.full((height, width, 3), 128, dtype=np.uint8)
    params = [cv2.IMWRITE_JPEG_PROGRESSIVE, 1] if progressive else []
    ok, data = cv2.imencode(".jpg", image, params)
    assert ok
    return data.tobytes()


def declaring(data: bytes, width: int, height: int) -> bytes:
    """``data`` with its SOF header's size replaced: a small file that claims a big image."""
    for sof in (b"\xff\xc0", b"\xff\xc2"):
        at = data.find(sof)
        if at >= 0:
            size = height.to_bytes(2, "big") + width.to_bytes(2, "big")
            return data[: at + 5] + size + data[at + 9 :]
    raise AssertionError("no SOF")


def test_jpeg_size_reads_the_frame_header() -> None:
    assert jpeg_size(_jpeg(64, 48)) == (64, 48)
    assert jpeg_size(_jpeg(33, 17, progressive=True)) == (33, 17)
    assert jpeg_size(declaring(_jpeg(16, 16), 16000, 16000)) == (16000, 16000)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "not a JPEG"),
        (b"\x89PNG\r\n", "not a JPEG"),
        (b"\xff\xd8\xff\xe0\x00\x10JFIF", "without a frame header"),
        (b"\xff\xd8\x00\x00\x00\x00", "marker expected at byte 2"),
        (b"\xff\xd8\xff\xe0\x00\x01\x00\x00", "length 1"),
        (b"\xff\xd8\xff\xda\x00\x08", "without a frame header"),
    ],
)
def test_jpeg_size_refuses_what_is_not_a_jpeg_frame(data: bytes, message: str) -> None:
    with pytest.raises(ReplyError, match=message):
        jpeg_size(data)


def test_a_zero_size_frame_is_refused() -> None:
    with pytest.raises(ReplyError, match="0x16 pixels"):
        jpeg_size(declaring(_jpeg(16, 16), 0, 16))
