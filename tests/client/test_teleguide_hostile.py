"""The console facing a hostile robot (issue 32): non-finite numbers, bad documents, a JPEG
bomb, endless bodies, a fusion that raises. Frames keep coming, ``/api/state`` answers, the
page is told the cause, and the console's memory stays bounded."""

from __future__ import annotations

import asyncio
import json
import logging
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from aiohttp.test_utils import TestServer

from client.teleguide import fusing
from tests.conftest import load_module

fakes: Any = load_module(Path(__file__).with_name("teleguide_fakes.py"))
threaded: Any = load_module(Path(__file__).resolve().parents[1] / "threaded_servers.py")
FakeRobot = fakes.FakeRobot
console_on = fakes.console_on


def _strict(text: str) -> Any:
    """JSON as a strict reader takes it: no NaN or Infinity."""

    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} in a page's JSON")

    return json.loads(text, parse_constant=refuse)


async def _more_frames(console: Any, count: int = 3, timeout: float = 10.0) -> None:
    seen = console.session.latest.seq
    async with asyncio.timeout(timeout):
        while console.session.latest.seq < seen + count:
            await asyncio.sleep(0.02)


async def _state(console: Any) -> Any:
    response = await console.client.get("/api/state", headers={"X-Teleguide-Token": console.token})
    assert response.status == 200
    return _strict(await response.text())


@pytest.mark.parametrize("age", ["nan", "inf", "-inf", "1e999", "-3", "12abc", "9" * 400])
async def test_a_laser_age_that_is_no_number_keeps_frames_coming(age: str) -> None:
    async with console_on(FakeRobot(laser_age=age)) as console:
        await _more_frames(console)
        assert console.session.latest.telemetry["laser_age_ms"] is None  # shown as unknown
        ws = await console.client.ws_connect(
            f"/ws?token={console.token}", headers={"Origin": console.origin}
        )
        try:
            message = await ws.receive()
            _strict(message.data)
        finally:
            await ws.close()
        assert (await _state(console))["status"]["state"] == "live"


STATUS_DOCUMENTS = {
    "overflowing move rate": b'{"robot": {"frame_rate_hz": 30}, "settings": {"move_rate": 1e999}}',
    "Infinity and NaN": b'{"robot": {"frame_rate_hz": NaN}, "settings": {"move_rate": Infinity}}',
    "5000 digits": b'{"robot": {"tick_count_ms": ' + b"9" * 5000 + b"}}",
    "200k nested [": b"[" * 200_000,
    "not JSON": b"<html>not json</html>",
    "an array": b"[1, 2, 3]",
    "settings a string": b'{"settings": "fast"}',
    "a huge move rate": b'{"settings": {"move_rate": 1e300}}',
}


@pytest.mark.parametrize("body", list(STATUS_DOCUMENTS.values()), ids=list(STATUS_DOCUMENTS))
async def test_a_hostile_status_document_costs_only_itself(body: bytes) -> None:
    robot = FakeRobot(status_raw=body)
    async with console_on(robot) as console:
        async with asyncio.timeout(10):  # two heartbeats read it
            while robot.asked("/status.json") < 2:
                await asyncio.sleep(0.05)
        await _more_frames(console)
        state = await _state(console)
        status = state["status"]
        assert status["state"] == "live"
        assert status["move_rate_hz"] == 8.0  # the default: the robot's number was no rate
        assert status["counters"]["document_failed"] >= 1
        assert "/status.json" in status["problem"]
        assert (await console.press("fow")).status == 200  # still drives


async def test_a_jpeg_bomb_is_skipped_and_counted_and_the_page_goes_on() -> None:
    ok, tiny = cv2.imencode(".jpg", np.zeros((8, 16, 3), np.uint8))
    assert ok
    bomb = bytearray(tiny.tobytes())
    sof = bomb.index(b"\xff\xc0")
    bomb[sof + 5 : sof + 9] = (32000).to_bytes(2, "big") * 2  # declares 32000 x 32000 px
    robot = FakeRobot()
    async with console_on(robot) as console:
        robot.body = bytes(bomb)
        async with asyncio.timeout(10):
            while console.session.state.counters["malformed"] < 3:
                await asyncio.sleep(0.02)
        robot.body = None
        await _more_frames(console)
        assert (await _state(console))["status"]["state"] == "live"


async def test_a_fusion_that_fails_is_logged_once_counted_shown_and_the_worker_goes_on(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    real = fusing.process_reply
    calls = 0

    def every_second_fails(*args: Any, **kwargs: Any) -> Any:
        nonlocal calls
        calls += 1
        if calls % 2 == 0:
            raise OverflowError("Python int too large to convert to C long")
        return real(*args, **kwargs)

    monkeypatch.setattr(fusing, "process_reply", every_second_fails)
    with caplog.at_level(logging.ERROR, logger="client.teleguide.fusing"):
        async with console_on(FakeRobot()) as console:
            async with asyncio.timeout(15):
                while console.session.state.counters["fusion_failed"] < 6:
                    await asyncio.sleep(0.02)
            await _more_frames(console)  # both workers still fuse
            status = (await _state(console))["status"]
    assert status["counters"]["fusion_failed"] >= 6
    assert "fusion failed" in status["problem"] and "OverflowError" in status["problem"]
    logged = [r for r in caplog.records if "fusion failed" in r.getMessage()]
    assert len(logged) == 1  # once, with its traceback
    assert logged[0].exc_info is not None


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM")


@pytest.mark.slow
@pytest.mark.parametrize("endless", ["/status.json", "/camera.json"])
def test_an_endless_document_stops_at_the_cap_and_memory_stays_bounded(
    endless: str, tmp_path: Path
) -> None:
    loop = threaded.ThreadLoop()
    try:

        async def serve() -> tuple[Any, TestServer]:
            robot = FakeRobot(endless=frozenset({endless}))
            server = TestServer(robot.app(), host="127.0.0.1")
            await server.start_server()
            return robot, server

        robot, server = loop.call(serve)
        out = tmp_path / "out"
        command = [sys.executable, "-m", "client.cli", "teleguide", "--port", "0"]
        command += ["--url", str(server.make_url("")).rstrip("/"), "--out", str(out)]
        command += ["--registration", "camera"]
        console = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # frames recorded, the document asked for
                frames = len(list(out.glob("*.jpg"))) if out.exists() else 0
                if frames >= 30 and robot.asked("/status.json") >= 3:
                    break
                assert console.poll() is None
                time.sleep(0.2)
            peak = _peak_rss_mb(console.pid)
        finally:
            console.send_signal(signal.SIGINT)
            output, _ = console.communicate(timeout=20)
        assert frames >= 30, output
        assert peak < 600, f"{peak:.0f} MB"
        assert "Traceback" not in output
        assert "more than" in output and endless in output  # said once, in one line
    finally:
        loop.call(server.close)
        loop.close()
