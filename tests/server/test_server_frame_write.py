"""A camera frame's reply is written head first, then the body from its own bytes; a small
reply is written as one joined copy; both are the same bytes on the wire."""

from __future__ import annotations

import asyncio
from typing import Any

from aiohttp import web
from aiohttp.base_protocol import BaseProtocol
from aiohttp.http_writer import StreamWriter
from aiohttp.test_utils import make_mocked_request

from server.app import FRAME_RESPONSE_FROM, STATE, FrameResponse, kept_reply, reply

from .conftest import MakeClient


class KeptWrites(asyncio.Transport):
    """A transport that keeps each ``write`` apart, as the socket would get them."""

    def __init__(self) -> None:
        super().__init__()
        self.writes: list[bytes] = []

    def write(self, data: Any) -> None:
        self.writes.append(bytes(data))

    def writelines(self, list_of_data: Any) -> None:
        self.write(b"".join(list_of_data))

    def is_closing(self) -> bool:
        return False

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        return default


async def written(response: web.Response, method: str = "GET") -> list[bytes]:
    """The writes ``response`` makes to its connection, in order."""
    transport = KeptWrites()
    protocol = BaseProtocol(asyncio.get_running_loop())
    protocol.connection_made(transport)
    writer = StreamWriter(protocol, asyncio.get_running_loop())
    request = make_mocked_request(method, "/frame.jpg", writer=writer, transport=transport)
    await response.prepare(request)
    await response.write_eof()
    return transport.writes


async def test_a_frame_goes_out_head_first_then_its_own_bytes() -> None:
    body = bytes(range(256)) * (FRAME_RESPONSE_FROM // 256 + 1)
    writes = await written(FrameResponse(body=body, headers={"ETag": '"7"'}))
    assert len(writes) == 2
    head, sent = writes
    assert head.startswith(b"HTTP/1.1 200 OK\r\n") and head.endswith(b"\r\n\r\n")
    assert f"Content-Length: {len(body)}\r\n".encode() in head
    assert b'ETag: "7"\r\n' in head
    assert sent == body


async def test_a_frame_is_the_same_bytes_as_aiohttps_joined_reply() -> None:
    body = b"\xff\xd8" + b"j" * FRAME_RESPONSE_FROM
    headers = {"Content-Type": "image/jpeg", "Date": "Sun, 20 Dec 2026 20:00:00 GMT"}
    apart = await written(FrameResponse(body=body, headers=headers))
    joined = await written(web.Response(body=body, headers=headers))
    assert len(joined) == 1
    assert b"".join(apart) == joined[0]


async def test_a_head_request_for_a_frame_gets_its_head_alone() -> None:
    body = b"j" * FRAME_RESPONSE_FROM
    writes = await written(FrameResponse(body=body), method="HEAD")
    assert len(writes) == 1
    assert f"Content-Length: {len(body)}\r\n".encode() in writes[0]
    assert writes[0].endswith(b"\r\n\r\n")


async def test_reply_writes_frames_apart_and_small_bodies_joined(
    make_client: MakeClient,
) -> None:
    client = await make_client()
    state = client.app[STATE]
    frame = reply(state, kept_reply(b"j" * FRAME_RESPONSE_FROM, {}), None)
    small = reply(state, kept_reply(b"j" * (FRAME_RESPONSE_FROM - 1), {}), None)
    assert isinstance(frame, FrameResponse)
    assert type(small) is web.Response


async def test_the_robots_frame_over_keep_alive_is_whole_every_time(
    make_client: MakeClient,
) -> None:
    client = await make_client(scene="lab", width=640, height=480)
    first = await client.get("/datilaserandimg.jpg")
    body = await first.read()
    assert len(body) >= FRAME_RESPONSE_FROM  # the frame this test is about is written apart
    for _ in range(3):  # the same pooled connection: every reply ends where its length says
        again = await client.get("/datilaserandimg.jpg")
        got = await again.read()
        assert again.status == 200 and got.startswith(b"\xff\xd8") and got.endswith(b"\xff\xd9")
        assert len(got) == int(again.headers["Content-Length"])
