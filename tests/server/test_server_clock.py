"""The replies' clock: the wall clock by default, the step clock for repeatable recordings."""

from __future__ import annotations

import pytest

from protocol.headers import TICK_WRAP, parse_server_header
from server.cli import main
from server.clock import StepClock, WallClock
from tests.server.conftest import MakeClient

DRIVE = (
    "laser.txt",
    "laser.fow.txt",
    "datilaserandimg.lft.jpg",
    "laser.jpg",
    "laser.txt",
    "stereo.rgh.jpg",
    "datilaserandimg.jpg",
)


def test_the_step_clock_moves_one_period_per_step_and_stands_otherwise() -> None:
    steps = [0]
    clock = StepClock(lambda: steps[0], 1000.0 / 30.0)
    assert clock.tick_count_ms() == 0
    assert clock.http_date() == "Fri, 01 Jan 2027 00:00:00 GMT"
    steps[0] = 3
    assert clock.tick_count_ms() == 100
    assert clock.laser_age_ms(-1e9) == 0.0
    steps[0] = 30 * 61
    assert clock.http_date() == "Fri, 01 Jan 2027 00:01:01 GMT"
    steps[0] = TICK_WRAP  # wraps like GetTickCount
    assert 0 <= clock.tick_count_ms() < TICK_WRAP


def test_the_wall_clock_counts_from_start() -> None:
    clock = WallClock()
    assert 0 <= clock.tick_count_ms() < 1000
    assert clock.http_date() is None


Reply = tuple[tuple[tuple[str, str], ...], bytes]


async def drive_once(make_client: MakeClient) -> list[Reply]:
    client = await make_client(scene="lab", clock="steps", seed=3, move_rate=1000.0)
    replies = []
    for name in DRIVE:
        response = await client.get("/" + name)
        assert response.status == 200, name
        replies.append((tuple(response.headers.items()), await response.read()))
    await client.close()
    return replies


async def test_the_same_drive_on_the_step_clock_gives_the_same_bytes(
    make_client: MakeClient,
) -> None:
    first, second = await drive_once(make_client), await drive_once(make_client)
    assert first == second
    headers = [dict(head) for head, _ in first]
    ticks = [
        parse_server_header(h["Server"]).tick_count_ms
        for h in headers
        if "Morduc" in h.get("Server", "")
    ]
    assert ticks == [67, 67, 100, 100]  # one frame period (30 fps) per step made
    assert {h["X-Laser-Age-Ms"] for h in headers if "X-Laser-Age-Ms" in h} == {"0"}
    assert {h["Date"] for h in headers} == {"Fri, 01 Jan 2027 00:00:00 GMT"}


def test_the_step_clock_refuses_a_real_device(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "0", "--clock", "steps", "--laser", "lms200:/dev/null"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("morduc-server: --clock steps needs the simulated camera, laser")
