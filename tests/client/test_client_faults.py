"""Client faults: the server restarting mid-run, replies cut short, replies with bad headers.

The client must retry (connection errors) or skip (replies that cannot be used), count it,
and go on with the run.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import re
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from client.cli import main
from client.output import INDEX_NAME
from server.process import SimulatedServer
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]
GOOD = (REPO / "fixtures/replies/lab/000019_datilaserandimg.jpg.http").read_bytes()
"""A recorded, well-formed ``datilaserandimg.jpg`` reply (it keeps the connection open)."""
FAST = ["--retries", "2", "--backoff", "0.01", "--timeout", "5"]


servers: Any = load_module(REPO / "tests" / "threaded_servers.py")


def frames_of(out: Path) -> list[dict[str, object]]:
    path = out / INDEX_NAME
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# A raw asyncio server: each request gets the next scripted answer.


@dataclass(frozen=True)
class Answer:
    """Bytes to send, then close the connection or keep it for the next request."""

    data: bytes
    close: bool = False


DROP = Answer(b"", close=True)
NO_CAMERA_MODEL = b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n"
"""Close the connection without a reply."""


def with_tick(data: bytes, tick: int) -> bytes:
    """``data`` with its ``Server: Morduc/`` TickCount set to ``tick`` (a new camera frame)."""
    return re.sub(rb"(Server: Morduc/)\d+", rb"\g<1>%d" % tick, data, count=1)


class RawScriptedServer:
    """A raw asyncio TCP server on 127.0.0.1 in its own thread, answering from a script.

    Each answer carries its request's own TickCount, as a live server's frames do, so that
    the client does not take the same recorded reply for a repeated frame.
    """

    def __init__(self, script: list[Answer], default: Answer = Answer(GOOD)) -> None:
        self.script = list(script)
        self.default = default
        self.paths: list[str] = []
        self._tcp = servers.RawTcpServer(self._handle)

    @property
    def url(self) -> str:
        url: str = self._tcp.url
        return url

    def __enter__(self) -> RawScriptedServer:
        self._tcp.__enter__()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._tcp.__exit__(*exc_info)

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while True:
                try:
                    head = await reader.readuntil(b"\r\n\r\n")
                except (asyncio.IncompleteReadError, ConnectionError):
                    return
                path = head.split(b" ", 2)[1].decode("latin-1")
                if path == "/camera.json":  # not scripted: this server has no camera model
                    writer.write(NO_CAMERA_MODEL)
                    await writer.drain()
                    continue
                self.paths.append(path)
                answer = self.script.pop(0) if self.script else self.default
                writer.write(with_tick(answer.data, len(self.paths)))
                await writer.drain()
                if answer.close:
                    return
        finally:
            writer.close()


def truncated(data: bytes) -> Answer:
    """The reply's head and half its body, then the connection closes."""
    head, body = data.split(b"\r\n\r\n", 1)
    return Answer(head + b"\r\n\r\n" + body[: len(body) // 2], close=True)


def warnings_of(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]


@pytest.mark.parametrize("command", ["run", "record"])
def test_a_reply_cut_short_is_counted_skipped_and_the_run_goes_on(
    command: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    script = [Answer(GOOD), truncated(GOOD), Answer(GOOD)]
    with RawScriptedServer(script) as server:
        code = main([command, "--url", server.url, "--frames", "4", "--out", str(tmp_path), *FAST])
        requests = len(server.paths)
    assert code == 0
    assert requests == 4  # the cut reply was not asked for again: its move was made
    summary = capsys.readouterr().out
    assert "1 malformed replies skipped" in summary, summary
    if command == "run":
        assert len(frames_of(tmp_path)) == 3
    else:
        assert len(list(tmp_path.glob("*.http"))) == 3
    assert any("body cut short" in w for w in warnings_of(caplog)), warnings_of(caplog)


HEADER_FAULTS = {
    "no colon": b"HTTP/1.1 200 OK\r\nThis is not a header\r\nContent-Length: 2\r\n\r\nxx",
    "bad status line": b"HTTP/1.1 OK\r\nContent-Length: 2\r\n\r\nxx",
    "bad length": b"HTTP/1.1 200 OK\r\nContent-Length: two\r\n\r\nxx",
    "two lengths": b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\nContent-Length: 3\r\n\r\nxx",
    "not http": b"MORDUC 1.0 HELLO\r\n\r\n",
}


@pytest.mark.parametrize("command", ["run", "record"])
def test_replies_with_bad_headers_are_counted_skipped_and_the_run_goes_on(
    command: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    bad_morduc = GOOD.replace(b"Server: Morduc/", b"Server: Morduc/x", 1)
    script = [Answer(GOOD)]
    for data in HEADER_FAULTS.values():
        script += [Answer(data, close=True), Answer(GOOD)]
    script.append(Answer(bad_morduc))
    frames = len(script) + 1
    with RawScriptedServer(script) as server:
        code = main(
            [command, "--url", server.url, "--frames", str(frames), "--out", str(tmp_path), *FAST]
        )
        requests = len(server.paths)
    assert code == 0
    assert requests == frames
    malformed = len(HEADER_FAULTS) + 1
    summary = capsys.readouterr().out
    assert f"{malformed} malformed replies skipped" in summary, summary
    if command == "run":
        assert len(frames_of(tmp_path)) == frames - malformed
    else:
        # record keeps a reply it could frame (the bad Server header) and flags it.
        index = [json.loads(line) for line in (tmp_path / "record.jsonl").read_text().splitlines()]
        assert len(index) == frames - len(HEADER_FAULTS)
        assert [i["problem"] is not None for i in index].count(True) == 1
    warnings = warnings_of(caplog)
    assert len(warnings) == malformed, warnings
    # One clear line each, naming what was wrong.
    assert all("\n" not in w for w in warnings), warnings
    assert any("Server" in w for w in warnings), warnings


@pytest.mark.parametrize("command", ["run", "record"])
def test_a_dropped_connection_is_retried_and_counted(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # "Connection: close" so that neither fetcher keeps a connection the server closed.
    last = Answer(GOOD.replace(b"\r\n", b"\r\nConnection: close\r\n", 1), close=True)
    script = [last, DROP, DROP]
    with RawScriptedServer(script, default=last) as server:
        code = main([command, "--url", server.url, "--frames", "3", "--out", str(tmp_path), *FAST])
        requests = len(server.paths)
    assert code == 0
    assert requests == 5
    written = frames_of(tmp_path) if command == "run" else list(tmp_path.glob("*.http"))
    assert len(written) == 3
    summary = capsys.readouterr().out
    retries = int(summary.split(" connection retries")[0].rsplit(" ", 1)[1])
    assert "0 malformed replies skipped" in summary, summary
    if command == "record":
        assert retries == 2, summary
    else:
        # aiohttp resends a GET once by itself after "Server disconnected" (RFC 9112
        # 9.3.1) and does not tell: one of the two drops may be retried unseen.
        assert 1 <= retries <= 2, summary


# The real server, killed and started again on the same port mid-run.


@pytest.fixture
def server_process(tmp_path: Path, free_port: int) -> Iterator[SimulatedServer]:
    """``morduc-server`` (simulated, small images) in a child process."""
    small = ["--width", "160", "--height", "120"]
    log = tmp_path / "server.log"
    with SimulatedServer(port=free_port, log_path=log, extra_args=small) as server:
        yield server


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "record"])
def test_the_server_restarting_mid_run_is_retried_with_back_off(
    command: str,
    server_process: SimulatedServer,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    out = tmp_path / "out"
    index = out / (INDEX_NAME if command == "run" else "record.jsonl")
    failures: list[str] = []

    def restart_mid_run() -> None:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if index.exists() and len(index.read_text().splitlines()) >= 3:
                break
            time.sleep(0.02)
        else:
            failures.append("the client wrote no 3 frames before the restart")
        server_process.kill()
        time.sleep(0.5)  # down for a while: the client's tries meet a refused connection
        server_process.start()

    restarter = threading.Thread(target=restart_mid_run, daemon=True)
    restarter.start()
    code = main(
        [
            command,
            "--url",
            f"http://127.0.0.1:{server_process.port}",
            "--moves",
            ",".join(["fow"] * 10),
            "--rate",
            "8",
            "--out",
            str(out),
            "--retries",
            "10",
            "--backoff",
            "0.05",
            "--timeout",
            "5",
        ]
    )
    restarter.join(timeout=30)
    assert not failures, failures
    assert code == 0
    summary = capsys.readouterr().out
    assert "0 malformed replies skipped" in summary, summary
    retries = int(summary.split(" connection retries")[0].rsplit(" ", 1)[1])
    assert retries >= 1, summary
    assert any("retry 1 of 10" in w for w in warnings_of(caplog)), warnings_of(caplog)
    if command == "run":
        xs = [r["odometry"]["x_mm"] for r in frames_of(out)]  # type: ignore[index]
        assert len(xs) == 10, xs
        # Every move is fow: the pose goes back only where the new server started from 0.
        assert any(later < earlier for earlier, later in itertools.pairwise(xs)), xs
    else:
        assert len(list(out.glob("*.http"))) == 10
