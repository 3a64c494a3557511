"""What an attacker tried: undecodable tokens, token guessing, viewers that leave, odd paths."""

from __future__ import annotations

import asyncio
import logging
import socket
import struct
from collections.abc import AsyncIterator
from typing import Any

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from server.access import TOKEN_FAILURE_BURST
from server.app import STATE, make_app
from server.config import load_settings
from tests.server.conftest import MakeClient

Client = TestClient[Any, web.Application]


async def raw_exchange(port: int, request: bytes) -> bytes:
    """Send ``request`` as bytes on a fresh connection; the whole answer."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(request)
    await writer.drain()
    answer = await asyncio.wait_for(reader.read(65536), 10.0)
    writer.close()
    await writer.wait_closed()
    return answer


async def test_a_token_that_is_not_utf8_is_403_not_500(make_client: MakeClient) -> None:
    client = await make_client(move_token="s3cret", scene="empty")
    port = client.server.port
    assert port is not None
    answer = await raw_exchange(
        port,
        b"GET /laser.lft.txt HTTP/1.1\r\nHost: x\r\nConnection: close\r\n"
        b"X-Morduc-Token: \xff\xfe\xc3\x28\r\n\r\n",
    )
    assert answer.startswith(b"HTTP/1.1 403"), answer[:80]
    assert b"X-Morduc-Token" in answer
    assert client.app[STATE].counters["500"] == 0


async def test_guessing_the_token_meets_429_even_with_the_right_one(
    make_client: MakeClient,
) -> None:
    client = await make_client(move_token="s3cret", scene="empty", move_rate=1000.0)
    statuses = []
    for guess in range(int(TOKEN_FAILURE_BURST) + 3):
        response = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": f"g{guess}"})
        statuses.append(response.status)
    assert statuses[: int(TOKEN_FAILURE_BURST)] == [403] * int(TOKEN_FAILURE_BURST)
    assert statuses[-1] == 429
    right = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": "s3cret"})
    assert right.status == 429  # the bucket is checked before the token
    assert "wrong move tokens" in await right.text()
    assert int(right.headers["Retry-After"]) >= 1
    assert (await client.get("/laser.txt")).status == 200  # reading needs no token


async def test_the_right_token_is_not_charged(make_client: MakeClient) -> None:
    client = await make_client(move_token="s3cret", scene="empty", move_rate=1000.0)
    for _ in range(int(TOKEN_FAILURE_BURST) * 2):
        response = await client.get("/laser.lft.txt?token=s3cret")
        assert response.status == 200


@pytest.mark.parametrize("path", ["/laser.fow.txt%3fx", "/laser.fow.txt%3Fx=1", "/laser.txt%23"])
async def test_an_encoded_query_mark_is_part_of_the_path_and_a_404(
    make_client: MakeClient, path: str
) -> None:
    client = await make_client(scene="empty")
    port = client.server.port
    assert port is not None
    before = client.app[STATE].robot.counter_values().get("moves", 0)
    answer = await raw_exchange(
        port, f"GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode()
    )
    assert answer.startswith(b"HTTP/1.1 404"), answer[:80]
    assert b"illegal resource" in answer
    assert client.app[STATE].robot.counter_values().get("moves", 0) == before


@pytest.fixture
async def served(free_port: int) -> AsyncIterator[tuple[web.Application, int]]:
    """The app served as ``morduc-server`` serves it (handlers are not cancelled when a
    client leaves, unlike under aiohttp's test server)."""
    app = make_app(load_settings(scene="empty", port=free_port))
    runner = web.AppRunner(app, handle_signals=False, access_log=None)
    await runner.setup()
    await web.TCPSite(runner, "127.0.0.1", free_port).start()
    try:
        yield app, free_port
    finally:
        await runner.cleanup()


async def test_a_stream_viewer_that_leaves_is_no_error(
    served: tuple[web.Application, int], caplog: pytest.LogCaptureFixture
) -> None:
    app, port = served
    state = app[STATE]
    caplog.set_level(logging.WARNING)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    loop = asyncio.get_running_loop()
    await loop.sock_connect(sock, ("127.0.0.1", port))
    await loop.sock_sendall(sock, b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
    # Never read: the server's writes pause on the full buffers (its frame count stops
    # growing), then the viewer vanishes while the server waits to write.
    frames = -1
    for _ in range(60):
        await asyncio.sleep(0.4)
        if state.streams and state.counters["stream_frames"] == frames:
            break
        frames = state.counters["stream_frames"]
    assert frames > 0
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()  # a reset, as a browser tab closing
    for _ in range(100):
        if not state.streams:
            break
        await asyncio.sleep(0.05)
    assert not state.streams
    assert state.counters["500"] == 0
    assert state.counters["streams_left"] == 1
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
