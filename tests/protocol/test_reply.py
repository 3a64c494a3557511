"""Whole replies: whole, byte by byte, with trailing bytes, legacy forms, against http.client."""

import http.client
import io

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import ReplyError
from protocol.headers import LASER_SAMPLES, LaserData, Odometry
from protocol.reply import (
    MorducReply,
    ReplyReader,
    build_morduc_reply,
    build_reply,
    morduc_headers,
    parse_reply,
)
from protocol.resources import all_resources, parse_resource

JPEG = b"\xff\xd8\xff\xe0" + bytes(range(256)) * 4 + b"\xff\xd9"
ODOMETRY = Odometry(5000, 100.0, -50.5, 10.0, 1, 420)
LASER = LaserData(tuple(420 + i for i in range(LASER_SAMPLES)))


def thesis_reply(body: bytes = JPEG) -> bytes:
    return build_morduc_reply(parse_resource("/datilaserandImg.fow.jpg"), body, ODOMETRY, LASER)


def test_thesis_reply_layout_in_order() -> None:
    raw = thesis_reply()
    head = raw.split(b"\r\n\r\n", 1)[0].decode().split("\r\n")
    assert head[0] == "HTTP/1.1 200 OK"
    assert head[1] == r"Server: Morduc/5000\100\-50.5\10\1\420"
    assert head[2].startswith("Data: Laser/420/421/")
    assert head[2].endswith("/600/")
    assert head[3] == "Content-Type: image/jpeg"
    assert head[4] == f"Content-Length: {len(JPEG)}"


def test_parse_whole() -> None:
    reply = parse_reply(thesis_reply())
    assert reply.status == 200
    assert reply.odometry == ODOMETRY
    assert reply.laser == LASER
    assert reply.image == JPEG
    assert reply.content_type == "image/jpeg"
    reply.check(parse_resource("/datilaserandimg.jpg"))


def test_byte_at_a_time() -> None:
    raw = thesis_reply()
    reader = ReplyReader()
    replies: list[MorducReply] = []
    for i in range(len(raw)):
        reader.feed(raw[i : i + 1])
        reply = reader.next_reply()
        if reply is not None:
            replies.append(reply)
            assert i == len(raw) - 1, "a reply must not complete before its last byte"
    assert len(replies) == 1
    assert replies[0].body == JPEG


def test_trailing_bytes_stay_for_the_next_reply() -> None:
    first = thesis_reply()
    second = build_reply(b"Laser/1/", [("Content-Type", "text/plain")])
    reader = ReplyReader()
    reader.feed(first + second + b"HTTP/1.1 2")
    assert reader.next_reply() == parse_reply(first)
    assert reader.next_reply() == parse_reply(second)
    assert reader.next_reply() is None
    assert reader.trailing == b"HTTP/1.1 2"


def test_parse_reply_rejects_trailing_bytes() -> None:
    with pytest.raises(ReplyError, match="3 bytes after the end of the reply"):
        parse_reply(thesis_reply() + b"xyz")


def test_legacy_thesis_form() -> None:
    laser = "/".join(["900"] * LASER_SAMPLES)
    raw = (
        "HTTP/1.1 200 OK\r\n"
        "Server:Morduc/77\\250\\-90\\0\\900\r\n"
        f"Data:Laser/{laser}/\r\n"
        "Content-Type: image/jpeg\r\n"
        f"Content-Lenght: {len(JPEG)}\r\n\r\n"
    ).encode() + JPEG
    reply = parse_reply(raw)
    assert reply.odometry == Odometry(77, None, 250.0, -90.0, 0, 900)
    assert reply.laser is not None
    assert reply.laser.min_mm == 900
    assert reply.body == JPEG


def test_body_framed_by_end_of_stream() -> None:
    raw = b"HTTP/1.1 200 OK\r\nContent-Type: image/jpeg\r\n\r\n" + JPEG
    reader = ReplyReader()
    reader.feed(raw)
    assert reader.next_reply() is None
    reader.feed_eof()
    reply = reader.next_reply()
    assert reply is not None
    assert reply.body == JPEG


def test_bare_newlines_are_tolerated() -> None:
    raw = b"HTTP/1.0 404 Not Found\nContent-Type: text/plain\nContent-Length: 3\n\nbad"
    reply = parse_reply(raw)
    assert (reply.status, reply.reason, reply.body, reply.http_version) == (
        404,
        "Not Found",
        b"bad",
        "1.0",
    )


def test_laser_txt_body_and_header() -> None:
    resource = parse_resource("/laser.txt")
    body = ("Laser/" + "/".join(["1500"] * LASER_SAMPLES) + "/").encode()
    raw = build_morduc_reply(resource, body, None, LaserData((1500,) * LASER_SAMPLES))
    reply = parse_reply(raw)
    reply.check(resource)
    assert reply.text == body.decode()
    assert reply.odometry is None


def test_laser_from_text_body_when_no_data_header() -> None:
    body = ("Laser/" + "/".join(["700"] * LASER_SAMPLES) + "/\r\n").encode()
    reply = parse_reply(build_reply(body, [("Content-Type", "text/plain")]))
    assert reply.laser == LaserData((700,) * LASER_SAMPLES)


@pytest.mark.parametrize(
    ("raw", "named"),
    [
        (b"GET / HTTP/1.1\r\n\r\n", "not an HTTP reply"),
        (b"HTTP/1.1 OK\r\n\r\n", "illegal status line"),
        (b"HTTP/1.1 200 OK\r\nNo colon here\r\n\r\n", "illegal header line"),
        (b"HTTP/1.1 200 OK\r\nContent-Length: 10\r\n\r\nabc", "body cut short: 3 of 10"),
        (b"HTTP/1.1 200 OK\r\nContent-Length: ten\r\n\r\n", "illegal Content-Length 'ten'"),
        (
            b"HTTP/1.1 200 OK\r\nContent-Length: 1\r\nContent-Lenght: 2\r\n\r\nab",
            "conflicting Content-Length",
        ),
        (b"HTTP/1.1 200 OK\r\nServer: x", "reply header cut short"),
        (b"", "empty input"),
        (
            b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n0\r\n\r\n",
            "chunked",
        ),
    ],
)
def test_framing_errors(raw: bytes, named: str) -> None:
    with pytest.raises(ReplyError, match=named):
        parse_reply(raw)


def test_oversized_header_is_refused() -> None:
    reader = ReplyReader(max_header_bytes=100)
    reader.feed(b"HTTP/1.1 200 OK\r\nX: " + b"a" * 200)
    with pytest.raises(ReplyError, match="longer than 100 bytes"):
        reader.next_reply()


def test_check_names_the_missing_part() -> None:
    resource = parse_resource("/datilaserandimg.jpg")
    no_data = parse_reply(
        build_reply(JPEG, [("Server", r"Morduc/1\0\0\0\0\0"), ("Content-Type", "image/jpeg")])
    )
    with pytest.raises(ReplyError, match=r"no 'Data: Laser/\.\.\.' header"):
        no_data.check(resource)
    not_jpeg = parse_reply(thesis_reply(body=b"GIF89a...."))
    with pytest.raises(ReplyError, match="not a JPEG"):
        not_jpeg.check(resource)
    bad_count = parse_reply(
        build_reply(
            JPEG,
            [
                ("Server", r"Morduc/1\0\0\0\0\0"),
                ("Data", "Laser/" + "/".join(["5"] * 180) + "/"),
                ("Content-Type", "image/jpeg"),
            ],
        )
    )
    with pytest.raises(ReplyError, match="expected 181 laser samples, got 180"):
        bad_count.check(resource)
    with pytest.raises(ReplyError, match="status 404"):
        parse_reply(build_reply(b"x", [], 404, "Not Found")).check(resource)


def test_non_morduc_server_header_is_not_odometry() -> None:
    reply = parse_reply(build_reply(b"", [("Server", "Python/3.11 aiohttp/3.9")]))
    assert reply.odometry is None


def test_builder_refuses_header_injection() -> None:
    with pytest.raises(ReplyError, match="illegal header"):
        build_reply(b"", [("X-Evil", "a\r\nSet-Cookie: x")])


def test_headers_need_their_parts() -> None:
    with pytest.raises(ReplyError, match="needs laser data"):
        morduc_headers(parse_resource("/laser.txt"), None, None)
    with pytest.raises(ReplyError, match="needs odometry"):
        morduc_headers(parse_resource("/stereo.jpg"), None, None)


class _FakeSocket:
    def __init__(self, data: bytes) -> None:
        self._file = io.BytesIO(data)

    def makefile(self, mode: str) -> io.BytesIO:
        return self._file


def stdlib_read(raw: bytes) -> tuple[int, list[tuple[str, str]], bytes]:
    response = http.client.HTTPResponse(_FakeSocket(raw))  # type: ignore[arg-type]
    response.begin()
    return response.status, response.getheaders(), response.read()


@given(
    st.sampled_from(all_resources()),
    st.binary(max_size=2000),
    st.lists(st.integers(0, 8191), min_size=LASER_SAMPLES, max_size=LASER_SAMPLES),
    st.integers(0, 2**32 - 1),
)
def test_cross_check_against_http_client(
    resource: object, body: bytes, samples: list[int], tick: int
) -> None:
    from protocol.resources import Resource

    assert isinstance(resource, Resource)
    raw = build_morduc_reply(
        resource, body, Odometry(tick, 1.5, 2.0, 3.0, 0, 10), LaserData(tuple(samples))
    )
    status, headers, stdlib_body = stdlib_read(raw)
    ours = parse_reply(raw)
    assert status == ours.status
    assert stdlib_body == ours.body == body
    assert headers == list(ours.headers)


@given(st.binary(max_size=300))
def test_random_bytes_only_raise_reply_errors(data: bytes) -> None:
    reader = ReplyReader()
    try:
        reader.feed(data)
        reader.feed_eof()
        reader.next_reply()
    except ReplyError:
        pass


def test_a_reply_parses_its_scan_once() -> None:
    samples = "/".join(str(100 + i) for i in range(LASER_SAMPLES))
    raw = build_reply(b"", [("Data", f"Laser/{samples}/"), ("Content-Type", "text/plain")])
    reply = parse_reply(raw)
    assert reply.laser is reply.laser
    assert reply.laser is not None and reply.laser.samples[:2] == (100, 101)
