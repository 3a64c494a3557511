"""The console's pages (issue 32): tokens no other site can mint or use, at most --max-pages
of them, and stalled pages that cannot grow the console's memory."""

from __future__ import annotations

import base64
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from aiohttp.test_utils import TestServer

from client.teleguide.pages import BROWSER_COOKIE, CONNECT_GRACE_S, PageTokens
from client.teleguide.server import CONSOLE
from server.process import free_port
from tests.conftest import load_module

fakes: Any = load_module(Path(__file__).with_name("teleguide_fakes.py"))
threaded: Any = load_module(Path(__file__).resolve().parents[1] / "threaded_servers.py")
FakeRobot = fakes.FakeRobot
console_on = fakes.console_on


def test_page_tokens_are_bound_to_their_browser_and_capped() -> None:
    now = [0.0]
    tokens = PageTokens(2, clock=lambda: now[0])
    browser, cookie = tokens.new_browser()
    assert tokens.browser_of(cookie) == browser
    assert tokens.browser_of(cookie[:-1] + ("A" if cookie[-1] != "A" else "B")) is None
    assert tokens.browser_of(f"{browser}.forged") is None
    assert tokens.browser_of(None) is None
    first = tokens.issue(browser)
    second = tokens.issue("another browser")
    assert first and second
    assert tokens.valid(first, browser)
    assert not tokens.valid(first, "another browser")  # a stolen token, another cookie
    assert not tokens.valid(first, None)
    assert tokens.open_socket(first)
    assert tokens.issue(browser) is None  # both places taken: the second one is fresh
    now[0] += CONNECT_GRACE_S + 1
    third = tokens.issue(browser)  # the second never connected: its place is taken
    assert third and not tokens.valid(second, "another browser")
    assert tokens.valid(first, browser)  # the open page keeps its place
    assert tokens.issue(browser) is None


async def test_only_the_console_s_own_loads_mint_a_token_and_a_cookie() -> None:
    async with console_on(FakeRobot(), watching=False) as console:
        client = console.client
        pages = len(console.client.server.app[CONSOLE].tokens)
        for dest in ("empty", "image", "script", "iframe"):
            response = await client.get(
                "/", headers={"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Dest": dest}
            )
            assert response.status == 403
            assert "not served to other sites" in await response.text()
            assert "Set-Cookie" not in response.headers
        linked = await client.get(
            "/",
            headers={
                "Sec-Fetch-Site": "cross-site",
                "Sec-Fetch-Mode": "navigate",
                "Sec-Fetch-Dest": "document",
            },
        )
        assert linked.status == 200
        text = await linked.text()
        assert "Open the console" in text and "teleguide-token" not in text
        assert len(console.client.server.app[CONSOLE].tokens) == pages  # nothing minted
        own = await client.get("/", headers={"Sec-Fetch-Site": "same-origin"})
        assert own.status == 200 and fakes.TOKEN_META.search(await own.text())
        assert len(console.client.server.app[CONSOLE].tokens) == pages + 1


async def test_the_first_load_sets_a_strict_cookie_the_token_needs() -> None:
    async with console_on(FakeRobot(), watching=False) as console:
        client = console.client
        client.session.cookie_jar.clear()
        response = await client.get("/")
        cookie = response.headers["Set-Cookie"]
        assert cookie.startswith(f"{BROWSER_COOKIE}=")
        assert "SameSite=Strict" in cookie and "HttpOnly" in cookie and "Path=/" in cookie
        token = fakes.TOKEN_META.search(await response.text())[1]
        headers = {"X-Teleguide-Token": token}
        assert (await client.get("/api/state", headers=headers)).status == 200
        again = await client.get("/")  # the same browser: its cookie stays
        assert "Set-Cookie" not in again.headers
        client.session.cookie_jar.clear()  # the token alone, as another site would send it
        refused = await client.get("/api/state", headers=headers)
        assert refused.status == 403
        assert "token is missing or expired" in await refused.text()


async def test_pages_beyond_max_pages_are_a_503() -> None:
    async with console_on(FakeRobot(), watching=False, max_pages=2) as console:
        client = console.client
        tokens = [console.token]
        response = await client.get("/")
        tokens.append(fakes.TOKEN_META.search(await response.text())[1])
        sockets = [
            await client.ws_connect(f"/ws?token={token}", headers={"Origin": console.origin})
            for token in tokens
        ]
        try:
            full = await client.get("/")
            assert full.status == 503
            assert "2 pages of this console are open (--max-pages)" in await full.text()
            assert full.headers["Retry-After"] == "5"
        finally:
            for ws in sockets:
                await ws.close()


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def _load_page(port: int) -> tuple[int, str | None, str | None]:
    """GET / on a raw socket: the status, the page token and the cookie."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nConnection: close\r\n\r\n" % port)
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    status = int(head.split()[1])
    token = fakes.TOKEN_META.search(body.decode("utf-8", "replace"))
    cookie = re.search(rb"Set-Cookie: (teleguide_browser=[^;]+)", head)
    return status, token[1] if token else None, cookie[1].decode() if cookie else None


def _stalled_page(port: int, token: str, cookie: str) -> socket.socket:
    """A page's WebSocket that never reads what it is sent."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET /ws?token={token} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
            f"Origin: http://127.0.0.1:{port}\r\nCookie: {cookie}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    return sock


@pytest.mark.slow
def test_300_stalled_pages_neither_grow_memory_nor_lock_the_operator_out(tmp_path: Path) -> None:
    loop = threaded.ThreadLoop()
    stalled: list[socket.socket] = []
    try:

        async def serve() -> TestServer:
            server = TestServer(FakeRobot().app(), host="127.0.0.1")
            await server.start_server()
            return server

        server = loop.call(serve)
        port = free_port()
        command = [sys.executable, "-m", "client.cli", "teleguide", "--port", str(port)]
        command += ["--url", str(server.make_url("")).rstrip("/"), "--max-pages", "8"]
        console = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=1).close()
                    break
                except OSError:
                    assert time.monotonic() < deadline and console.poll() is None
                    time.sleep(0.2)
            time.sleep(1.0)
            before = _rss_mb(console.pid)
            statuses = []
            for _ in range(300):
                status, token, cookie = _load_page(port)
                statuses.append(status)
                if token is not None and cookie is not None:
                    stalled += [_stalled_page(port, token, cookie) for _ in range(3)]
            time.sleep(3.0)  # frames pile up for the stalled pages, as far as they can
            grown = _rss_mb(console.pid) - before
            assert statuses.count(200) <= 8 + 1  # the cap (one more once a place frees)
            assert statuses.count(503) >= 290
            assert grown < 60, f"grew {grown:.0f} MB"
            for sock in stalled:
                sock.close()
            stalled.clear()
            deadline = time.monotonic() + 30
            while _load_page(port)[0] != 200:  # the stalled pages' places come free again
                assert time.monotonic() < deadline
                time.sleep(0.5)
        finally:
            console.send_signal(signal.SIGINT)
            output, _ = console.communicate(timeout=20)
        assert b"Traceback" not in output
    finally:
        for sock in stalled:
            sock.close()
        loop.call(server.close)
        loop.close()
