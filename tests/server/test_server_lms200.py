"""The server over a real LMS200 peer: the emulator on a pty, read through pyserial."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from protocol.headers import parse_data_header
from server.lms200.emulator import LMS200Emulator
from server.lms200.scanner import room_scan

from .conftest import MakeClient

Client = TestClient[Any, web.Application]


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[LMS200Emulator]:
    with LMS200Emulator(room_scan, tmp_path / "ttyLMS") as lms:
        yield lms


async def until(client: Client, path: str, ok: Any, timeout: float = 8.0) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        response = await client.get(path)
        body = await response.read()
        if ok(response, body):
            return response
        if time.monotonic() > deadline:
            raise AssertionError(f"{path}: {response.status} {body[:200]!r} {response.headers}")
        await asyncio.sleep(0.05)


async def test_laser_from_the_lms200(make_client: MakeClient, emulator: LMS200Emulator) -> None:
    spec = f"lms200:{emulator.link}?baud=9600&target_baud=38400&mode=continuous"
    client = await make_client(laser=spec, scene="empty")
    response = await until(client, "/laser.txt", lambda r, _: r.status == 200)
    laser = parse_data_header(response.headers["Data"])
    assert laser == room_scan()
    assert 0 <= int(response.headers["X-Laser-Age-Ms"]) < 500
    status = json.loads(await (await client.get("/status.json")).text())
    device = status["robot"]["laser"]["device"]
    assert device["scans"] >= 1 and device["baud"] == 38400
    assert status["robot"]["sources"]["laser"].startswith("lms200")


async def test_no_scan_yet_is_503_then_stale_laser_refuses_forward(
    make_client: MakeClient, tmp_path: Path
) -> None:
    link = tmp_path / "ttyLMS"
    client = await make_client(laser=f"lms200:{link}?target_baud=38400", scene="empty")
    early = await until(client, "/laser.txt", lambda r, b: b"cannot open" in b)
    assert early.status == 503
    text = await early.text()
    assert "no laser scan yet: cannot open LMS200 port" in text, text
    status = json.loads(await (await client.get("/status.json")).text())
    assert "No such file or directory" in status["robot"]["laser"]["error"]
    with LMS200Emulator(room_scan, link) as lms:
        await until(client, "/laser.txt", lambda r, _: r.status == 200)
        ok = await client.get("/laser.fow.txt")
        assert ok.headers["X-Morduc-Motion"] == "ok"
        # long enough that a loaded machine's slow polling still sees the laser go stale
        lms.disconnect(3.0)
        back = time.monotonic() + 3.0
        refused = await until(
            client,
            "/laser.fow.txt",
            lambda r, _: r.headers.get("X-Morduc-Motion", "").startswith("refused laser"),
        )
        assert refused.status == 200
        await until(
            client,
            "/laser.txt",
            lambda r, _: (
                r.status == 200
                and int(r.headers["X-Laser-Age-Ms"]) < 200
                and time.monotonic() > back
            ),
            timeout=15.0,
        )
        # back within the reconnect back-off and the start-up sequence at 9600 baud
        assert time.monotonic() - back < 6.0
        status = json.loads(await (await client.get("/status.json")).text())
        assert status["robot"]["laser"]["device"]["reconnects"] >= 1
