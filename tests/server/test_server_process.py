"""The server as a process: graceful shutdown with a stream open, oversized and bad requests."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from protocol.reply import ReplyReader


@pytest.fixture
def server(free_port: int) -> Iterator[tuple[subprocess.Popen[str], int]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "--port", str(free_port), "--scene", "empty"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert f"serving http://127.0.0.1:{free_port}/" in line, line + proc.stderr.read()
    try:
        yield proc, free_port
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def raw_request(port: int, data: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(data)
        chunks = []
        try:
            while chunk := sock.recv(65536):
                chunks.append(chunk)
                if b"\r\n\r\n" in b"".join(chunks):
                    break
        except (ConnectionResetError, TimeoutError):
            pass
    return b"".join(chunks)


def status_of(raw: bytes) -> int:
    return int(raw.split(b" ", 2)[1])


@pytest.mark.slow
def test_sigterm_ends_open_streams_and_exits(server: tuple[subprocess.Popen[str], int]) -> None:
    proc, port = server
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    sock.sendall(b"GET /stream.mjpg?view=laser HTTP/1.1\r\nHost: x\r\n\r\n")
    assert sock.recv(65536).startswith(b"HTTP/1.1 200 OK")
    started = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 0
    # streams end and sources close within aiohttp's 2 s shutdown timeout plus a capture
    assert time.monotonic() - started < 8.0
    sock.close()
    _, err = proc.communicate()
    assert "Traceback" not in err


@pytest.mark.slow
@pytest.mark.parametrize(
    "request_bytes",
    [
        b"GET /" + b"a" * 20000 + b".jpg HTTP/1.1\r\nHost: x\r\n\r\n",
        b"GET /stereo.jpg HTTP/1.1\r\nHost: x\r\nX-Big: " + b"b" * 20000 + b"\r\n\r\n",
        b"GARBAGE\r\n\r\n",
        b"GET /stereo.jpg HTTP/9.9\r\n\r\n",
        b"GET /stereo.jpg HTTP/1.1\r\nHost x\r\n\r\n",
    ],
)
def test_oversized_and_malformed_requests_are_4xx(
    server: tuple[subprocess.Popen[str], int], request_bytes: bytes
) -> None:
    _, port = server
    raw = raw_request(port, request_bytes)
    assert 400 <= status_of(raw) < 500, raw[:200]


@pytest.mark.slow
def test_keep_alive_replies_parse_back_to_back(server: tuple[subprocess.Popen[str], int]) -> None:
    _, port = server
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(b"GET /laser.txt HTTP/1.1\r\nHost: x\r\n\r\n" * 3)
        reader = ReplyReader()
        replies = []
        while len(replies) < 3:
            chunk = sock.recv(65536)
            assert chunk
            reader.feed(chunk)
            while (reply := reader.next_reply()) is not None:
                replies.append(reply)
    assert [r.status for r in replies] == [200, 200, 200]
    assert all(r.laser is not None for r in replies)
