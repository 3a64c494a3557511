"""The ``--unix`` socket: a proxy's way in that no viewer's address can pose as."""

from __future__ import annotations

import asyncio
import os
import socket
import stat
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from aiohttp import web

from server.app import make_app as make_robot_app
from server.config import SettingsError, load_settings
from server.listen import CONNECTIONS
from server.sites import start_site

Serve = Callable[..., Awaitable[tuple[web.AppRunner, int]]]
TOKEN = {"X-Morduc-Token": "s3cret"}


@pytest.fixture
def sock_path(tmp_path: Path) -> Path:
    return tmp_path / "robot.sock"


@pytest.fixture
async def serve() -> AsyncIterator[Serve]:
    """``await serve(**settings)``: the app listening as ``morduc-server`` would; its runner
    and TCP port."""
    runners: list[web.AppRunner] = []

    async def start(**overrides: Any) -> tuple[web.AppRunner, int]:
        settings = load_settings(**{"scene": "empty", "port": 0, **overrides})
        runner, _ = await start_site(make_robot_app(settings), settings)
        runners.append(runner)
        return runner, runner.addresses[0][1]

    yield start
    for runner in runners:
        await runner.cleanup()


async def exchange(
    request: bytes, path: Path | None = None, port: int | None = None, source: str = "127.0.0.1"
) -> bytes:
    """``request`` on a fresh connection over the Unix socket ``path`` or TCP ``port``; the
    whole answer (the request says ``Connection: close``)."""
    if path is not None:
        reader, writer = await asyncio.open_unix_connection(str(path))
    else:
        reader, writer = await asyncio.open_connection("127.0.0.1", port, local_addr=(source, 0))
    writer.write(request)
    answer = await asyncio.wait_for(reader.read(), 10.0)
    writer.close()
    return answer


def move(forwarded_for: str | None = None) -> bytes:
    lines = [
        "GET /laser.lft.txt HTTP/1.1",
        "Host: robot",
        "Connection: close",
        *(f"{k}: {v}" for k, v in TOKEN.items()),
    ]
    if forwarded_for is not None:
        lines.append(f"X-Forwarded-For: {forwarded_for}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


async def test_the_unix_socket_proxy_names_the_client_and_a_tcp_viewer_cannot(
    serve: Serve, sock_path: Path
) -> None:
    runner, port = await serve(
        unix=sock_path,
        trusted_proxy="unix",
        allow_move="10.0.0.0/8",
        move_token="s3cret",
        move_rate=1000.0,
    )
    assert str(sock_path) in runner.addresses
    via_proxy = await exchange(move("10.1.2.3"), path=sock_path)
    assert via_proxy.startswith(b"HTTP/1.1 200"), via_proxy[:200]
    outside = await exchange(move("192.0.2.5"), path=sock_path)
    assert outside.startswith(b"HTTP/1.1 403")
    assert b"192.0.2.5 (via the proxy on the unix socket)" in outside
    # a viewer on the robot's machine, straight to TCP, claims to be the proxy's client
    for source in ("127.0.0.1", "127.0.0.2"):
        posing = await exchange(move("10.1.2.3"), port=port, source=source)
        assert posing.startswith(b"HTTP/1.1 403"), posing[:200]
        assert f"moves are not allowed from {source};".encode() in posing


async def test_an_untrusted_unix_socket_names_no_client(serve: Serve, sock_path: Path) -> None:
    await serve(unix=sock_path, move_token="s3cret")
    answer = await exchange(move("127.0.0.1"), path=sock_path)
    assert answer.startswith(b"HTTP/1.1 403")
    assert b"the unix socket's proxy is not trusted (--trusted-proxy unix)" in answer
    read = await exchange(
        b"GET /laser.txt HTTP/1.1\r\nHost: r\r\nConnection: close\r\n\r\n", path=sock_path
    )
    assert read.startswith(b"HTTP/1.1 200")  # reading needs no address


async def test_a_proxy_that_names_no_client_moves_nothing(serve: Serve, sock_path: Path) -> None:
    await serve(unix=sock_path, trusted_proxy="unix", move_token="s3cret")
    answer = await exchange(move(), path=sock_path)
    assert answer.startswith(b"HTTP/1.1 403")
    assert b"the proxy on the unix socket named no client" in answer


async def test_the_socket_file_has_its_mode_and_goes_when_the_server_stops(
    serve: Serve, sock_path: Path
) -> None:
    runner, _ = await serve(unix=sock_path, unix_mode="600")
    info = os.stat(sock_path)
    assert stat.S_ISSOCK(info.st_mode) and stat.S_IMODE(info.st_mode) == 0o600
    await runner.cleanup()
    assert not sock_path.exists()
    runner, _ = await serve(unix=sock_path)
    assert stat.S_IMODE(os.stat(sock_path).st_mode) == 0o660  # the default


async def test_a_stale_socket_file_is_replaced_and_a_live_one_refused(
    serve: Serve, sock_path: Path
) -> None:
    stale = socket.socket(socket.AF_UNIX)
    stale.bind(str(sock_path))  # bound, never listening: what a killed server leaves
    stale.close()
    await serve(unix=sock_path)
    answer = await exchange(
        b"GET /laser.txt HTTP/1.1\r\nHost: r\r\nConnection: close\r\n\r\n", path=sock_path
    )
    assert answer.startswith(b"HTTP/1.1 200")
    with pytest.raises(SettingsError, match="another server listens on it"):
        await serve(unix=sock_path)
    answer = await exchange(
        b"GET /laser.txt HTTP/1.1\r\nHost: r\r\nConnection: close\r\n\r\n", path=sock_path
    )
    assert answer.startswith(b"HTTP/1.1 200")  # the first server's socket is untouched


async def test_the_proxys_connections_count_only_toward_max_connections(
    serve: Serve, sock_path: Path
) -> None:
    runner, _ = await serve(unix=sock_path, max_connections_per_client=2, header_timeout_s=30.0)
    held = [await asyncio.open_unix_connection(str(sock_path)) for _ in range(5)]
    for reader, writer in held:
        writer.write(b"GET /laser.txt HTTP/1.1\r\nHost: r\r\n\r\n")
        assert (await asyncio.wait_for(reader.readline(), 10.0)).startswith(b"HTTP/1.1 200")
    stats = runner.app[CONNECTIONS].stats()
    assert stats["open"] == 5 and stats["clients"] == 0 and stats["refused_client"] == 0
    for _, writer in held:
        writer.close()
