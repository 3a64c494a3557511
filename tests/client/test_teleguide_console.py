"""The teleguide console's endpoints against a fake robot: moves, security, options, frames."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest
from aiohttp import WSMsgType
from aiohttp.test_utils import TestServer

from client.fetch import USER_AGENT
from client.fusion import Eye
from client.output import INDEX_NAME, FrameWriter
from client.teleguide.options import TeleguideConfig
from client.teleguide.session import RobotSession
from protocol.resources import Move
from tests.conftest import load_module

fakes: Any = load_module(Path(__file__).with_name("teleguide_fakes.py"))
FakeRobot = fakes.FakeRobot
console_on = fakes.console_on


async def test_a_move_is_forwarded_with_the_thesis_request_and_the_token() -> None:
    robot = FakeRobot()
    async with console_on(robot, token="s3cret") as console:
        response = await console.press("fow")
        assert response.status == 200
        body = await response.json()
        assert body["motion"] == "ok"
        assert robot.moves == ["/datilaserandimg.fow.jpg"]
        headers = next(h for path, h in robot.requests if path == "/datilaserandimg.fow.jpg")
        assert headers["X-Morduc-Token"] == "s3cret"
        assert headers["User-agent"] == USER_AGENT
        status = console.session.status()
        assert status["last_move"] == {"move": "fow", "cause": "key fow", "motion": "ok"}


async def test_a_refused_move_shows_a_banner_until_the_next_move() -> None:
    robot = FakeRobot(motion="refused obstacle 280", scan=fakes.scan_with({100: 530}))
    async with console_on(robot) as console:
        assert (await console.press("fow")).status == 200
        status = console.session.status()
        assert status["banner"] == "refused: obstacle 280 mm from the hull, 10° left"
        assert status["counters"]["refused"] == 1
        robot.motion = "ok"
        assert (await console.press("bak")).status == 200
        assert console.session.status()["banner"] is None


@pytest.mark.parametrize(
    ("headers", "reason"),
    [
        ({"Origin": "http://evil.example"}, "Origin http://evil.example"),
        ({}, "Origin missing"),
        ({"Sec-Fetch-Site": "cross-site"}, "Sec-Fetch-Site cross-site"),
        ({"X-Teleguide-Token": "guessed"}, "token"),
    ],
)
async def test_a_move_from_anywhere_but_the_page_is_refused(
    headers: dict[str, str], reason: str
) -> None:
    robot = FakeRobot()
    async with console_on(robot) as console:
        sent = console.page_headers()
        sent.update(headers)
        if not headers:
            del sent["Origin"]
        response = await console.press("fow", **sent)
        assert response.status == 403
        assert reason in await response.text()
        assert robot.moves == []


async def test_a_rebound_host_name_is_refused() -> None:
    robot = FakeRobot()
    async with console_on(robot) as console:
        host = f"evil.example:{console.client.port}"
        response = await console.press(
            "fow", **console.page_headers(Host=host, Origin=f"http://{host}")
        )
        assert response.status == 403
        assert "Host" in await response.text()
        assert robot.moves == []


async def test_429_retry_after_is_honoured_and_passed_to_the_page() -> None:
    robot = FakeRobot()
    robot.answers.append((429, {"Retry-After": "2"}))
    async with console_on(robot) as console:
        first = await console.press("fow")
        assert first.status == 429
        assert first.headers["Retry-After"] == "2"
        assert (await first.json())["retry_after_s"] == pytest.approx(2.0)
        again = await console.press("fow")  # within the robot's wait: not sent at all
        assert again.status == 429
        assert robot.moves == ["/datilaserandimg.fow.jpg"]


async def test_moves_are_spaced_within_the_robot_s_move_rate() -> None:
    robot = FakeRobot(move_rate=20.0)
    async with console_on(robot, repeat_hz=50.0) as console:
        await console.first_frame()
        assert console.session.repeat_hz < 20.0
        loop = asyncio.get_running_loop()
        started = loop.time()
        results = await asyncio.gather(*(console.press("fow") for _ in range(4)))
        assert [r.status for r in results] == [200] * 4
        assert loop.time() - started >= 3 / 20.0
        assert robot.x_mm == 400.0


async def test_a_bad_option_is_refused_next_to_its_field_and_nothing_changes() -> None:
    robot = FakeRobot()
    async with console_on(robot) as console:
        before = console.session.config
        response = await console.client.post(
            "/api/options",
            json={"changes": {"fusion.alpha": "2", "fusion.mode": "lines", "timeout": "soon"}},
            headers=console.page_headers(),
        )
        assert response.status == 422
        errors = (await response.json())["errors"]
        assert set(errors) == {"fusion.alpha", "timeout"}
        assert "less than or equal to 1" in errors["fusion.alpha"]
        assert console.session.config == before


async def test_a_good_option_applies_to_the_next_frame() -> None:
    robot = FakeRobot()
    async with console_on(robot) as console:
        await console.first_frame()
        response = await console.client.post(
            "/api/options",
            json={"changes": {"fusion.mode": "lines", "fusion.max_line_dist_mm": "3000"}},
            headers=console.page_headers(),
        )
        assert response.status == 200
        fields = {f["name"]: f for f in (await response.json())["options"]}
        assert fields["fusion.mode"]["value"] == "lines"
        seen = console.session.latest.seq
        async with asyncio.timeout(10):
            while console.session.latest.seq == seen:
                await asyncio.sleep(0.01)
        assert console.session.latest.telemetry["mode"] == "lines"


async def test_modes_and_the_eye_change_by_control() -> None:
    async with console_on(FakeRobot()) as console:
        assert (await console.press("mode2")).status == 200
        assert console.session.config.fusion.mode.value == "lines"
        eyes = []
        for _ in range(len(Eye)):
            response = await console.press("eye")
            eyes.append((await response.json())["status"]["eye"])
        assert eyes == [eye.value for eye in (*Eye, Eye.LEFT)][1:]  # every choice, then back
        config = console.session.config
        assert (await console.press("stop")).status == 200
        assert console.session.config is config  # stop only ends the page's repeat
        unknown = await console.press("jump")
        assert unknown.status == 400
        assert "unknown control 'jump'" in await unknown.text()


async def test_state_needs_the_page_token_and_never_shows_the_robot_token() -> None:
    async with console_on(FakeRobot(), token="s3cret") as console:
        assert (await console.client.get("/api/state")).status == 403
        response = await console.client.get(
            "/api/state", headers={"X-Teleguide-Token": console.token}
        )
        assert response.status == 200
        text = await response.text()
        assert "s3cret" not in text
        state = json.loads(text)
        assert {c["name"] for c in state["controls"]} >= {"fow", "bak", "lft", "rgh", "stop"}
        names = {f["name"] for f in state["options"]}
        assert {"url", "token", "repeat_hz", "fusion.mode", "fusion.canny_aperture"} <= names


async def test_the_websocket_pushes_each_frame_then_its_jpeg() -> None:
    async with console_on(FakeRobot()) as console:
        refused = await console.client.get(f"/ws?token={console.token}")
        assert refused.status == 403  # no Origin: not the page
        ws = await console.client.ws_connect(
            f"/ws?token={console.token}", headers={"Origin": console.origin}
        )
        try:
            async with asyncio.timeout(10):
                while True:
                    message = await ws.receive()
                    assert message.type is WSMsgType.TEXT
                    data = json.loads(message.data)
                    if data["type"] == "frame":
                        break
                jpeg = await ws.receive()
            assert jpeg.type is WSMsgType.BINARY
            assert jpeg.data[:2] == b"\xff\xd8"
            telemetry = data["telemetry"]
            assert telemetry["odometry"]["collisions"] == 0b11
            assert len(telemetry["laser"]) == 181
            assert telemetry["laser_age_ms"] == 12.0
            assert telemetry["fov_bearings"] == [130, 50]
            assert data["status"]["reachable"] is True
        finally:
            await ws.close()


async def test_one_fusion_per_camera_frame(tmp_path: Path) -> None:
    robot = FakeRobot(fps=10.0)
    with FrameWriter(tmp_path) as writer:
        async with console_on(robot, writer=writer) as console:
            async with asyncio.timeout(30):
                while console.session.state.counters["fused"] < 5:
                    await asyncio.sleep(0.05)
            session = console.session
    counters = session.status()["counters"]  # the loops have stopped: no more frames
    requests = len(robot.requests)
    records = [json.loads(line) for line in (tmp_path / INDEX_NAME).read_text().splitlines()]
    ticks = [r["odometry"]["tick_count_ms"] for r in records]
    assert len(ticks) >= 5
    assert ticks == sorted(set(ticks))  # each camera frame fused once, in order
    assert counters["fused"] == len(records)
    assert requests <= 6 * len(records) + 4  # paced (unpaced: hundreds)


async def test_recording_names_the_key_that_caused_each_move(tmp_path: Path) -> None:
    with FrameWriter(tmp_path) as writer:
        async with console_on(FakeRobot(), writer=writer) as console:
            await console.first_frame()
            assert (await console.press("fow")).status == 200
            async with asyncio.timeout(30):  # the move's frame is written (stills follow it)
                while '"move": "fow"' not in (tmp_path / INDEX_NAME).read_text():
                    await asyncio.sleep(0.02)
    records = [json.loads(line) for line in (tmp_path / INDEX_NAME).read_text().splitlines()]
    moved = [r for r in records if r["move"] == "fow"]
    assert len(moved) == 1
    assert moved[0]["cause"] == "key fow"
    assert moved[0]["resource"] == "datilaserandimg.fow.jpg"
    assert (tmp_path / moved[0]["file"]).exists()
    assert all(r["cause"] is None for r in records if r["move"] is None)


async def test_an_unreachable_robot_is_reported_once_and_retried(free_port: int) -> None:
    notices: list[str] = []
    config = TeleguideConfig(url=f"http://127.0.0.1:{free_port}", backoff=0.05, timeout=1.0)
    session = RobotSession(config, notice=notices.append)
    await session.start()
    try:
        async with asyncio.timeout(10):
            while session.state.unreachable is None:
                await asyncio.sleep(0.01)
        await asyncio.sleep(0.3)  # more failed tries, still one notice
        status = session.status()
        assert status["problem"].startswith("robot unreachable")
        assert len(notices) == 1
        result = await session.move(Move.FORWARD, "key ArrowUp")
        assert result.status == 409  # offline: not sent
        assert "driving blind is refused" in result.text
    finally:
        await session.stop()


async def test_with_nobody_watching_the_console_asks_only_for_a_heartbeat() -> None:
    robot = FakeRobot()
    async with console_on(robot, watching=False) as console:
        await asyncio.sleep(2.5)
        assert robot.asked("/datilaserandimg.jpg") == 0  # no page, no --out: no frames
        assert 1 <= robot.asked("/status.json") <= 4  # one a second
        with console.session.watching():  # a page opens: the frames come at once
            await console.first_frame()
        assert robot.asked("/datilaserandimg.jpg") >= 1


async def test_a_subscriber_receives_each_fetched_frame_and_each_verdict() -> None:
    robot = FakeRobot(fps=20.0)
    async with console_on(robot, watching=False) as console:
        session = console.session
        with (
            session.replies.subscribe(kept=64) as replies,
            session.verdicts.subscribe() as verdicts,
        ):
            async with asyncio.timeout(10):  # a subscriber alone is enough to fetch frames
                first = await replies.get()
                while not session.liveness().live:
                    await asyncio.sleep(0.01)
            assert first.move is None and first.order.fresh
            outcome = await session.move(Move.FORWARD, "foxglove /cmd_vel")
            assert outcome.status == 200
            assert await verdicts.get() == outcome
            ticks = [first.stamp.tick_ms]
            async with asyncio.timeout(10):
                while True:
                    reply = await replies.get()
                    if reply.move is Move.FORWARD:
                        assert reply.motion == "ok" and reply.cause == "foxglove /cmd_vel"
                        break
                    ticks.append(reply.stamp.tick_ms)
            assert ticks == sorted(set(ticks))  # each frame once, in order
        assert session.latest is None  # nobody needed them fused


async def test_the_token_goes_only_to_the_robot_it_was_given_for_and_never_to_a_page() -> None:
    other = FakeRobot(run="another-robot")
    other_server = TestServer(other.app(), host="127.0.0.1")
    await other_server.start_server()
    try:
        async with console_on(FakeRobot(), token="for-the-first") as console:
            page = await (await console.client.get("/")).text()
            toml = await console.client.get(
                "/api/config.toml", headers={"X-Teleguide-Token": console.token}
            )
            ws = await console.client.ws_connect(
                f"/ws?token={console.token}", headers={"Origin": console.origin}
            )
            messages = [await ws.receive() for _ in range(4)]
            await ws.close()
            said = page + await toml.text() + "".join(str(m.data) for m in messages)
            assert "for-the-first" not in said
            url = str(other_server.make_url("")).rstrip("/")
            response = await console.client.post(
                "/api/options", json={"changes": {"url": url}}, headers=console.page_headers()
            )
            assert response.status == 200
            assert console.session.config.token is None
            await console.first_frame()
            assert (await console.press("fow")).status == 200
        (headers,) = [h for path, h in other.requests if path == "/datilaserandimg.fow.jpg"]
        assert "X-Morduc-Token" not in headers
    finally:
        await other_server.close()


async def test_a_restarted_robot_starts_the_view_over_at_once() -> None:
    robot = FakeRobot()
    async with console_on(robot) as console:
        await asyncio.sleep(1.0)  # an old TickCount a second ahead of the restarted one
        old = console.session.latest.stamp
        robot.run = "fake-robot-run-2"  # the robot restarts: another run, TickCount anew
        robot.started = asyncio.get_running_loop().time()
        async with asyncio.timeout(5):
            while console.session.latest.stamp.epoch == old.epoch:
                await asyncio.sleep(0.01)
        await console.first_frame()  # live again
        assert console.session.latest.stamp.tick_ms < old.tick_ms
        assert console.session.state.counters["restarts"] >= 1


@pytest.mark.parametrize(
    ("status", "said", "banner"),
    [
        (
            403,
            "move fow needs the move token (header X-Morduc-Token or query token=); none",
            "not moved: the robot wants its move token: give it under Network, token",
        ),
        (
            403,
            "moves are not allowed from 127.0.0.1; read-only services still answer",
            "not moved: the robot takes no moves from this console's address",
        ),
        (
            429,
            "too many moves from 127.0.0.1: at most 10 per second",
            "not moved: too many moves: the robot takes at most 10 a second",
        ),
        (
            429,
            "too many wrong move tokens from 127.0.0.1: at most 1 per second",
            "not moved: the move token was wrong too often: the robot waits a while",
        ),
        (500, "something broke", "not moved: the robot answered 500: something broke"),
    ],
)
async def test_a_robot_s_refusal_is_a_banner_in_operator_words(
    status: int, said: str, banner: str
) -> None:
    robot = FakeRobot(refusal_text=said)
    robot.answers.append((status, {"Retry-After": "1"} if status == 429 else {}))
    async with console_on(robot) as console:
        response = await console.press("fow")
        assert response.status == (status if status in (403, 429) else 502)
        assert (await response.json())["text"] == banner
        assert console.session.status()["banner"] == banner
        assert (await console.press("fow")).status in (200, 429)  # the next one: as it comes
