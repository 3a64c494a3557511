"""The request loop: the thesis's request, retries with back-off, raw recording."""

from __future__ import annotations

from pathlib import Path

import pytest
from aiohttp import web
from aiohttp.test_utils import TestServer

from client.fetch import USER_AGENT, HttpFetcher, RawFetcher, thesis_request
from client.plan import FetchError, RetryPolicy, drive_plan, parse_moves, parse_server_url
from protocol.errors import ReplyError
from protocol.reply import parse_reply
from protocol.resources import Extension, Move, Resource, Service
from tests.conftest import load_module

fakes = load_module(Path(__file__).with_name("client_fakes.py"))

FOW = Resource(Service.DATILASERANDIMG, Move.FORWARD, Extension.JPG)
FAST = RetryPolicy(retries=3, backoff_s=0.01, backoff_max_s=0.05, timeout_s=5.0)


def test_the_request_is_the_thesis_s() -> None:
    assert thesis_request(FOW, "10.0.0.7") == (
        b"GET /datilaserandimg.fow.jpg HTTP/1.1\r\n"
        b"Host: 10.0.0.7\r\n"
        b"User-agent: MorducTeleGuide/0.1\r\n"
        b"\r\n"
    )


def test_moves_parse_and_plan() -> None:
    assert parse_moves("fow, FOW,lft\nrgh # turn\nnone bak") == [
        Move.FORWARD,
        Move.FORWARD,
        Move.LEFT,
        Move.RIGHT,
        None,
        Move.BACKWARD,
    ]
    with pytest.raises(ValueError, match="unknown move 'jump'"):
        parse_moves("fow,jump")
    plan = [r.name for r in drive_plan(Service.DATILASERANDIMG, [Move.FORWARD, Move.LEFT], 4)]
    assert plan == [
        "datilaserandimg.fow.jpg",
        "datilaserandimg.lft.jpg",
        "datilaserandimg.jpg",
        "datilaserandimg.jpg",
    ]
    assert len(list(drive_plan(Service.STEREO, [Move.FORWARD] * 3, None))) == 3
    assert [r.name for r in drive_plan(Service.STEREOLASER, [], 1)] == ["stereolaser.txt"]


def test_server_url_must_be_http() -> None:
    assert parse_server_url("http://127.0.0.1:8080").port == 8080
    for bad in ("ftp://x", "127.0.0.1:8080", "http://"):
        with pytest.raises(ValueError, match="server URL"):
            parse_server_url(bad)


async def test_http_fetcher_sends_the_thesis_headers() -> None:
    seen: list[tuple[str, list[tuple[bytes, bytes]]]] = []

    async def handler(request: web.Request) -> web.Response:
        seen.append((request.path, list(request.raw_headers)))
        raw = parse_reply(fakes.morduc_reply(request.path))
        response = web.Response(body=raw.body, content_type="image/jpeg")
        for name, value in raw.headers:
            if name.lower() in ("server", "data"):
                response.headers[name] = value
        return response

    app = web.Application()
    app.router.add_get("/{name}", handler)
    async with TestServer(app, host="127.0.0.1") as server:
        async with HttpFetcher(str(server.make_url("/")), FAST) as fetcher:
            fetched = await fetcher.fetch(FOW)
    path, headers = seen[0]
    assert path == "/datilaserandimg.fow.jpg"
    # Exactly the thesis's two headers, spelt as it spells them.
    assert [name for name, _ in headers] == [b"Host", b"User-agent"]
    assert headers[1][1] == USER_AGENT.encode()
    fetched.reply.check(FOW)
    assert fetched.reply.laser is not None and fetched.reply.odometry is not None
    assert fetched.attempts == 1


async def test_connection_errors_are_retried_with_back_off() -> None:
    with fakes.ScriptedServer([fakes.DROP, fakes.DROP]) as server:
        async with HttpFetcher(server.url, FAST) as fetcher:
            fetched = await fetcher.fetch(FOW)
        # Three requests reached the server; aiohttp itself may absorb one disconnect.
        assert len(server.requests) == 3
        assert fetcher.retried >= 1 and fetched.attempts == fetcher.retried + 1
        fetched.reply.check(FOW)


async def test_an_unreachable_server_fails_after_the_retries(free_port: int) -> None:
    policy = RetryPolicy(retries=2, backoff_s=0.01, timeout_s=2.0)
    async with HttpFetcher(f"http://127.0.0.1:{free_port}", policy) as fetcher:
        with pytest.raises(FetchError, match="after 3 tries"):
            await fetcher.fetch(FOW)
        assert fetcher.retried == 2


def test_back_off_doubles_up_to_its_cap() -> None:
    policy = RetryPolicy(backoff_s=0.5, backoff_max_s=3.0)
    assert [policy.delay(n) for n in range(1, 6)] == [0.5, 1.0, 2.0, 3.0, 3.0]


async def test_raw_fetcher_keeps_the_bytes_as_received() -> None:
    legacy = fakes.legacy_reply(3)
    with fakes.ScriptedServer([legacy]) as server:
        async with RawFetcher(server.url, FAST) as fetcher:
            first = await fetcher.fetch(FOW)
            second = await fetcher.fetch(FOW.without_move())
        assert server.connections == 1  # kept alive
        assert server.requests[0] == thesis_request(FOW, f"127.0.0.1:{server.port}")
        assert first.raw == legacy
        assert second.raw == server.sent[1]
    assert first.reply.odometry is not None and first.reply.odometry.x_mm is None
    first.reply.check(FOW)


async def test_raw_fetcher_reconnects_after_a_drop() -> None:
    with fakes.ScriptedServer([fakes.DROP]) as server:
        async with RawFetcher(server.url, FAST) as fetcher:
            fetched = await fetcher.fetch(FOW)
        assert fetched.attempts == 2
        assert fetched.raw == server.sent[0]


async def test_garbage_is_a_reply_error_not_a_crash() -> None:
    with fakes.ScriptedServer([b"SSH-2.0-OpenSSH\r\n\r\n"]) as server:
        async with RawFetcher(server.url, FAST) as fetcher:
            with pytest.raises(ReplyError, match="not an HTTP reply"):
                await fetcher.fetch(FOW)
            fetched = await fetcher.fetch(FOW)
        fetched.reply.check(FOW)


async def test_busy_statuses_are_retried_then_passed_on() -> None:
    busy = b"HTTP/1.1 503 Service Unavailable\r\nRetry-After: 1\r\nContent-Length: 0\r\n\r\n"
    with fakes.ScriptedServer([busy]) as server:
        async with RawFetcher(server.url, FAST) as fetcher:
            fetched = await fetcher.fetch(FOW)
        assert fetched.attempts == 2 and fetched.reply.status == 200
    with fakes.ScriptedServer([], default=busy.replace(b"After: 1", b"After: 0")) as server:
        async with RawFetcher(server.url, FAST) as fetcher:
            fetched = await fetcher.fetch(FOW)
        assert fetched.reply.status == 503 and fetched.attempts == FAST.retries + 1
        with pytest.raises(ReplyError, match="status 503"):
            fetched.reply.check(FOW)
