"""What an attacker tried: undecodable tokens, token guessing, viewers that leave, odd paths."""

from __future__ import annotations

import asyncio
import contextlib
import errno
import itertools
import json
import logging
import re
import socket
import struct
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import pytest
from aiohttp import web
from aiohttp.http_exceptions import BadHttpMessage
from aiohttp.test_utils import TestClient

from server import access, sites
from server.access import TOKEN_FAILURE_BURST, TOKEN_FAILURES_PER_S
from server.app import STATE, ServerState, make_app
from server.config import load_settings
from server.sites import GuardedSite, ParserRejections, QuietAcceptErrors, start_site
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


async def test_after_five_wrong_tokens_the_right_one_still_moves(
    make_client: MakeClient,
) -> None:
    client = await make_client(move_token="s3cret", scene="empty", move_rate=1000.0)
    for guess in range(int(TOKEN_FAILURE_BURST)):
        response = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": f"g{guess}"})
        assert response.status == 403
        assert "needs the move token" in await response.text()
    started = time.monotonic()
    right = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": "s3cret"})
    assert right.status == 200, await right.text()
    assert right.headers["X-Morduc-Motion"] == "ok"
    # it waited for the guessing bucket to refill, one guess's worth: a lower bound only
    assert time.monotonic() - started >= 0.9 / TOKEN_FAILURES_PER_S
    assert (await client.get("/laser.txt")).status == 200  # reading needs no token


async def test_guesses_are_looked_at_no_faster_than_the_bucket_refills(
    make_client: MakeClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    rate = 5.0  # a faster bucket than the real one, so that the test is short
    monkeypatch.setattr(access, "TOKEN_FAILURES_PER_S", rate)
    client = await make_client(move_token="s3cret", scene="empty", move_rate=1000.0)
    started = time.monotonic()
    for guess in range(int(TOKEN_FAILURE_BURST)):  # the burst, answered at once
        response = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": f"g{guess}"})
        assert response.status == 403

    async def guess(n: int) -> int:
        response = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": f"w{n}"})
        await response.read()
        return response.status

    statuses = await asyncio.gather(*(guess(n) for n in range(30)))
    elapsed = time.monotonic() - started
    assert set(statuses) == {403, 429}
    # every guess answered 403 was compared: the burst, then one per refill however fast
    # they came (an upper bound in the time taken: a slow machine only loosens it)
    compared = TOKEN_FAILURE_BURST + statuses.count(403)
    assert compared <= TOKEN_FAILURE_BURST + rate * elapsed + 1
    right = await client.get("/laser.lft.txt", headers={"X-Morduc-Token": "s3cret"})
    assert right.status == 200  # and the right token still moves


async def test_beyond_the_waiters_a_token_is_refused_at_once_and_the_waiters_go_in_turn() -> None:
    rate = 20.0
    bucket = access.TokenBuckets(rate=rate, capacity=1.0)
    assert bucket.take("10.0.0.1")  # empty now: the next token comes in 50 ms
    loop = asyncio.get_running_loop()
    compared: list[float] = []

    async def wrong_guess() -> None:  # as MoveAccess does: wait, compare, charge
        assert await bucket.wait("10.0.0.1", 3)
        compared.append(loop.time())
        bucket.take("10.0.0.1")

    started = loop.time()
    waiters = [asyncio.create_task(wrong_guess()) for _ in range(3)]
    await asyncio.sleep(0)
    assert await bucket.wait("10.0.0.1", 3) is False  # three already wait: no fourth
    assert await bucket.wait("10.0.0.2", 3) is True  # another client has its own bucket
    await asyncio.gather(*waiters)
    # one at a time, one refill apart (lower bounds: a slow machine only spreads them more)
    assert compared[-1] - started >= 0.9 * len(compared) / rate
    assert all(b - a >= 0.9 / rate for a, b in itertools.pairwise(compared))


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


@dataclass
class Served:
    """A server started as ``morduc-server`` starts it."""

    app: web.Application
    site: GuardedSite
    port: int

    @property
    def state(self) -> ServerState:
        return self.app[STATE]


ServeApp = Callable[..., Awaitable[Served]]


@pytest.fixture
async def serve_app() -> AsyncIterator[ServeApp]:
    """``await serve_app(**settings)``: the app behind :func:`start_site` on a free port (its
    handlers are not cancelled when a client leaves, unlike under aiohttp's test server)."""
    runners: list[web.AppRunner] = []

    async def serve(**overrides: Any) -> Served:
        settings = load_settings(**{"scene": "empty", "port": 0, **overrides})
        app = make_app(settings)
        runner, site = await start_site(app, settings)
        runners.append(runner)
        return Served(app, site, runner.addresses[0][1])

    yield serve
    for runner in runners:
        await runner.cleanup()


async def test_a_stream_viewer_that_leaves_is_no_error(
    serve_app: ServeApp, caplog: pytest.LogCaptureFixture
) -> None:
    served = await serve_app()
    state, port = served.state, served.port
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


GREEDY, OTHER = "127.0.0.2", "127.0.0.3"
"""Two more loopback addresses, as two clients."""


async def connect(
    port: int, host: str = "127.0.0.1", source: str | None = None
) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    local = (source, 0) if source is not None else None
    return await asyncio.open_connection(host, port, local_addr=local)


async def wait_until_async(condition: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Poll ``condition`` on the event loop for up to ``timeout_s``; whether it came true."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not condition():
        if asyncio.get_running_loop().time() > deadline:
            return False
        await asyncio.sleep(0.02)
    return True


async def read_to_eof(reader: asyncio.StreamReader, within: float = 10.0) -> bytes:
    """Everything until the server closes the connection (fails if it does not)."""
    return await asyncio.wait_for(reader.read(), within)


GET = b"GET /laser.txt HTTP/1.1\r\nHost: x\r\n\r\n"


async def read_reply(reader: asyncio.StreamReader) -> bytes:
    """One whole reply with a ``Content-Length``: its head (the body is read and dropped)."""
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10.0)
    length = int(head.split(b"Content-Length: ")[1].split(b"\r\n")[0])
    await reader.readexactly(length)
    return head


async def test_silent_and_half_sent_connections_are_closed_at_the_head_deadline(
    serve_app: ServeApp,
) -> None:
    served = await serve_app(header_timeout_s=0.5)
    silent = [await connect(served.port) for _ in range(20)]
    half = [await connect(served.port) for _ in range(20)]
    for _, writer in half:
        writer.write(b"GET /laser.txt HTTP/1.1\r\nHost: x\r\n")

    async def trickle(writer: asyncio.StreamWriter) -> None:
        # one header byte every 0.1 s: bytes arriving do not move the deadline
        with contextlib.suppress(ConnectionError):
            for _ in range(100):
                writer.write(b"X")
                await writer.drain()
                await asyncio.sleep(0.1)

    trickles = [asyncio.create_task(trickle(writer)) for _, writer in half]
    reader, writer = await connect(served.port)  # a real client is served meanwhile
    writer.write(GET)
    assert (await reader.readuntil(b"\r\n")).startswith(b"HTTP/1.1 200")
    writer.close()
    assert [await read_to_eof(r) for r, _ in silent] == [b""] * 20
    for r, _ in half:
        assert (await read_to_eof(r)).startswith(b"HTTP/1.1 408 Request Timeout")
    for task in trickles:
        task.cancel()
    for _, w in silent + half:
        w.close()
    assert served.site.guard.counters["head_timeouts"] == 40
    for _ in range(50):
        if not served.site.guard.live:
            break
        await asyncio.sleep(0.05)
    assert not served.site.guard.live


async def test_whole_heads_keep_alive_and_streams_outlive_the_head_deadline(
    serve_app: ServeApp,
) -> None:
    served = await serve_app(header_timeout_s=0.3, keepalive_timeout_s=30.0)
    reader, writer = await connect(served.port)
    for piece in (b"GET /laser.txt HTTP/1.1\r\n", b"Host: x\r\n", b"\r\n"):
        writer.write(piece)  # a head in pieces, whole within the deadline
        await asyncio.sleep(0.05)
    assert (await read_reply(reader)).startswith(b"HTTP/1.1 200")
    await asyncio.sleep(0.6)  # idle past the head deadline, inside the keep-alive one
    writer.write(GET + GET)  # and two pipelined
    for _ in range(2):
        assert (await read_reply(reader)).startswith(b"HTTP/1.1 200")
    writer.close()
    reader, writer = await connect(served.port)
    writer.write(b"GET /stream.mjpg?view=laser HTTP/1.1\r\nHost: x\r\n\r\n")
    await reader.readuntil(b"\r\n\r\n")
    frames = served.state.counters["stream_frames"]
    deadline = asyncio.get_running_loop().time() + 1.0
    while asyncio.get_running_loop().time() < deadline:
        await reader.read(65536)
    assert served.state.counters["stream_frames"] > frames
    assert served.site.guard.counters["head_timeouts"] == 0
    writer.close()


async def test_an_idle_keep_alive_connection_is_closed(serve_app: ServeApp) -> None:
    served = await serve_app(keepalive_timeout_s=0.5)
    reader, writer = await connect(served.port)
    writer.write(GET)
    await read_reply(reader)
    assert await read_to_eof(reader) == b""
    writer.close()


async def test_beyond_max_connections_new_ones_get_503_and_close(serve_app: ServeApp) -> None:
    served = await serve_app(max_connections=3, header_timeout_s=30.0)
    held = [await connect(served.port) for _ in range(3)]
    await asyncio.sleep(0.1)
    reader, writer = await connect(served.port)
    refused = await read_to_eof(reader, within=2.0)
    assert refused.startswith(b"HTTP/1.1 503")
    assert b"Retry-After: 1" in refused
    assert refused.endswith(b"too many connections to the robot server\n")
    writer.close()
    assert served.site.guard.counters["refused_full"] == 1
    held[0][1].close()
    await asyncio.sleep(0.2)
    reader, writer = await connect(served.port)
    writer.write(b"GET /status.json HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
    answer = await read_to_eof(reader)
    assert answer.startswith(b"HTTP/1.1 200")
    connections = json.loads(answer.split(b"\r\n\r\n", 1)[1])["connections"]
    assert connections == {
        "open": 3,
        "max": 3,
        "clients": 1,
        "most_from_one_client": 3,
        "max_per_client": 64,
        "refused_client": 0,
        "refused_full": 1,
        "head_timeouts": 0,
    }
    writer.close()
    for _, w in held[1:]:
        w.close()


async def test_beyond_max_connections_per_client_its_new_ones_get_503_and_others_pass(
    serve_app: ServeApp,
) -> None:
    served = await serve_app(max_connections_per_client=3, header_timeout_s=30.0)
    held = [await connect(served.port, source=GREEDY) for _ in range(3)]
    await asyncio.sleep(0.1)
    reader, writer = await connect(served.port, source=GREEDY)
    refused = await read_to_eof(reader, within=2.0)
    assert refused.startswith(b"HTTP/1.1 503")
    assert b"Retry-After: 1" in refused
    assert refused.endswith(b"too many connections from your address: at most 3 from one client\n")
    writer.close()
    others = [await connect(served.port, source=OTHER) for _ in range(3)]  # a bucket of its own
    for other_reader, other in others:
        other.write(GET)
        assert (await read_reply(other_reader)).startswith(b"HTTP/1.1 200")
    guard = served.site.guard
    assert guard.counters["refused_client"] == 1 and guard.counters["refused_full"] == 0
    stats = guard.stats()
    assert (stats["clients"], stats["most_from_one_client"], stats["open"]) == (2, 3, 6)
    held[0][1].close()  # one of its connections closes: the greedy client may open one more
    assert await wait_until_async(lambda: guard.per_client.get(GREEDY) == 2)
    reader, writer = await connect(served.port, source=GREEDY)
    writer.write(GET)
    assert (await read_reply(reader)).startswith(b"HTTP/1.1 200")
    for _, w in [*held[1:], *others, (reader, writer)]:
        w.close()


async def test_a_trusted_proxy_counts_only_toward_max_connections(serve_app: ServeApp) -> None:
    served = await serve_app(
        max_connections_per_client=2, max_connections=6, trusted_proxy=f"{GREEDY}/32"
    )
    held = [await connect(served.port, source=GREEDY) for _ in range(6)]
    for reader, writer in held:
        writer.write(GET)
        assert (await read_reply(reader)).startswith(b"HTTP/1.1 200")
    reader, writer = await connect(served.port, source=OTHER)
    assert (await read_to_eof(reader, within=2.0)).startswith(b"HTTP/1.1 503")  # full
    assert served.site.guard.counters["refused_full"] == 1
    assert served.site.guard.stats()["clients"] == 0  # the proxy is no one client
    for _, w in [*held, (reader, writer)]:
        w.close()


async def test_beyond_max_streams_a_viewer_gets_503_with_retry_after(
    serve_app: ServeApp,
) -> None:
    served = await serve_app(max_streams=1)
    reader, writer = await connect(served.port)
    writer.write(b"GET /stream.mjpg?view=laser HTTP/1.1\r\nHost: x\r\n\r\n")
    assert (await reader.readuntil(b"\r\n")).startswith(b"HTTP/1.1 200")
    second_reader, second = await connect(served.port)
    second.write(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
    answer = await read_to_eof(second_reader)
    assert answer.startswith(b"HTTP/1.1 503")
    assert b"Retry-After: 5" in answer
    assert b"too many stream viewers (at most 1)" in answer
    assert served.state.counters["streams_refused"] == 1
    writer.close()
    second.close()


async def test_requests_the_parser_rejects_are_one_quiet_line(
    serve_app: ServeApp, caplog: pytest.LogCaptureFixture
) -> None:
    served = await serve_app()
    caplog.set_level(logging.DEBUG, logger="aiohttp.server")
    for _ in range(30):
        reader, writer = await connect(served.port)
        writer.write(b"GET /laser.txt HTTP/1.1\r\nHost: x\r\nno colon here\r\n\r\n")
        assert (await read_to_eof(reader)).split(b"\r\n")[0].endswith(b" 400 Bad Request")
        writer.close()
    records = [r for r in caplog.records if r.name == "aiohttp.server"]
    assert len(records) <= 1  # one a while: an earlier test may have had this while's line
    for record in records:
        assert record.levelno == logging.WARNING
        assert record.exc_info is None
        assert "refused a malformed request from 127.0.0.1" in record.getMessage()


def test_a_parser_rejection_line_names_the_reason_and_counts_the_rest() -> None:
    quiet = ParserRejections()
    lines = []
    for _ in range(5):
        try:
            raise BadHttpMessage("Invalid header value char:\n\n  b'x'\n   ^")
        except BadHttpMessage as err:
            record = logging.LogRecord(
                "aiohttp.server",
                logging.ERROR,
                __file__,
                1,
                "Error handling request from %s",
                ("10.1.2.3",),
                (type(err), err, err.__traceback__),
            )
        if quiet.filter(record):
            lines.append(record)
    assert len(lines) == 1
    assert lines[0].getMessage() == (
        "refused a malformed request from 10.1.2.3: Invalid header value char "
        "(0 more since the last report)"
    )
    assert quiet.suppressed == 4
    other = logging.LogRecord("aiohttp.server", logging.ERROR, __file__, 1, "boom", (), None)
    assert quiet.filter(other) and other.levelno == logging.ERROR  # real errors stay


def test_accept_at_the_fd_limit_is_one_line_a_while(caplog: pytest.LogCaptureFixture) -> None:
    loop = asyncio.new_event_loop()
    passed_on: list[dict[str, Any]] = []
    loop.set_exception_handler(lambda _loop, context: passed_on.append(context))
    quiet = QuietAcceptErrors(loop)
    caplog.set_level(logging.WARNING, logger="server.sites")
    try:
        for _ in range(1000):
            quiet(
                loop,
                {
                    "message": "socket.accept() out of system resource",
                    "exception": OSError(errno.EMFILE, "Too many open files"),
                },
            )
        quiet(loop, {"message": "something else", "exception": ValueError("x")})
    finally:
        loop.close()
    lines = [r for r in caplog.records if r.name == "server.sites"]
    assert len(lines) == 1
    assert "Too many open files" in lines[0].getMessage()
    assert quiet.suppressed == 999
    assert [c["message"] for c in passed_on] == ["something else"]


def test_max_connections_is_kept_inside_the_fd_limit(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(sites.resource, "getrlimit", lambda _which: (256, 256))
    set_to: list[tuple[int, int]] = []
    monkeypatch.setattr(sites.resource, "setrlimit", lambda _which, lim: set_to.append(lim))
    assert sites.connection_budget(100) == 100
    assert sites.connection_budget(512) == 256 - sites.FD_RESERVE
    assert "beyond the file-descriptor limit 256" in caplog.text
    monkeypatch.setattr(sites.resource, "getrlimit", lambda _which: (256, 4096))
    assert sites.connection_budget(512) == 512
    assert set_to[-1] == (512 + sites.FD_RESERVE, 4096)


def _ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as sock:
            sock.bind(("::1", 0))
    except OSError:
        return False
    return socket.has_dualstack_ipv6()


@pytest.mark.skipif(not _ipv6_loopback(), reason="no IPv6 loopback or dual-stack sockets here")
async def test_host_unspecified_ipv6_listens_on_ipv4_too(serve_app: ServeApp) -> None:
    served = await serve_app(host="::")
    assert served.site.dual_stack
    for host in ("::1", "127.0.0.1"):
        reader, writer = await connect(served.port, host)
        writer.write(GET)
        assert (await reader.readuntil(b"\r\n")).startswith(b"HTTP/1.1 200"), host
        writer.close()


async def test_the_index_names_the_laser_source_and_links_only_what_answers(
    make_client: MakeClient,
) -> None:
    client = await make_client(scene="empty")
    page = await (await client.get("/")).text()
    assert "Camera sim, laser sim." in page
    assert "primary" not in page
    links = re.findall(r'href="([^"]+)"', page)
    assert "/laser.txt" in links and "/status.json" in links
    assert "/stereolaser.txt" not in links and "/scan.json?source=stereo" not in links
    assert "/stereolaser.txt <em>(503 here: the server runs without a stereo scan" in page
    for link in links:
        response = await client.get(link.replace("&amp;", "&"))
        if "stream.mjpg" not in link:
            await response.read()
        assert response.status == 200, link
        response.close()


async def test_the_index_with_both_lasers_links_the_stereo_scan(make_client: MakeClient) -> None:
    client = await make_client(scene="lab", laser="both")
    page = await (await client.get("/")).text()
    assert "laser sim (the stereo scan beside it, in X-Stereo-Laser)" in page
    assert 'href="/stereolaser.txt"' in page
    assert "503 here" not in page
