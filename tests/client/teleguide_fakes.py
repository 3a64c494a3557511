"""Test helpers for the teleguide console: a scriptable fake robot and a console on it."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aiohttp import web
from aiohttp.test_utils import TestClient, TestServer

from client.output import FrameWriter
from client.teleguide.options import TeleguideConfig
from client.teleguide.server import make_app
from client.teleguide.session import RobotSession
from protocol.headers import LaserData, Odometry
from protocol.reply import morduc_headers
from protocol.resources import parse_resource
from tests.conftest import load_module

client_fakes = load_module(Path(__file__).with_name("client_fakes.py"))
laser, stereo_jpeg = client_fakes.laser, client_fakes.stereo_jpeg


def fake_camera_model() -> str:
    """The lab's camera model for the fake robot's 160x120 eyes (a quarter of the size)."""
    eye = {"width": 160, "height": 120, "fx": 96.1, "fy": 96.1, "cx": 79.5, "cy": 59.5}
    return json.dumps(
        {
            "left": eye,
            "right": eye,
            "baseline_mm": 120.0,
            "head_forward_mm": 100.0,
            "head_height_mm": 1000.0,
            "laser_height_mm": 300.0,
        }
    )


def scan_with(obstacles: dict[int, int], free_mm: int = 5000) -> LaserData:
    """A scan with nothing within ``free_mm`` but the given ``{bearing: range_mm}``."""
    samples = [free_mm] * 181
    for bearing, range_mm in obstacles.items():
        samples[bearing] = range_mm
    return LaserData(tuple(samples))


TOKEN_META = re.compile(r'name="teleguide-token" content="([^"]+)"')


@dataclass
class FakeRobot:
    """A Morduc server in the test's event loop: frames at ``fps``, moves step x by 100 mm.

    ``answers`` scripts the next move replies: ``(status, headers)``; ``motion`` is the
    ``X-Morduc-Motion`` of made moves.
    """

    fps: float = 30.0
    move_rate: float = 10.0
    motion: str = "ok"
    answers: list[tuple[int, dict[str, str]]] = field(default_factory=list)
    refusal_text: str = "scripted refusal"
    """The body of a scripted refusal (``answers`` with a status other than 200)."""
    requests: list[tuple[str, Any]] = field(default_factory=list)
    x_mm: float = 0.0
    started: float = field(default_factory=lambda: asyncio.get_running_loop().time())
    scan: LaserData = field(default_factory=lambda: laser(1))
    safety_view: dict[str, Any] | None = None
    """``/safety.json``'s document (None: the robot has none, 404)."""
    status_body: dict[str, Any] | None = None
    """``/status.json``'s document instead of the default one."""
    status_raw: bytes | None = None
    """``/status.json``'s bytes, whatever they are (a hostile robot)."""
    endless: frozenset[str] = frozenset()
    """Documents (``/status.json``, ``/camera.json``) sent as a body that never ends."""
    laser_age: str = "12"
    """The ``X-Laser-Age-Ms`` of every reply."""
    body: bytes | None = None
    """The image body of every reply instead of a stereo frame."""
    camera_model: str | None = None
    """``/camera.json`` (None: the robot has none, 404)."""
    verdicts_of_safety: bool = False
    """Moves answer what ``safety_view`` says they would (the contract of issue 31)."""
    run: str = "fake-robot-run-1"

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/status.json", self.status)
        app.router.add_get("/safety.json", self.safety)
        app.router.add_get("/camera.json", self.camera)
        app.router.add_get("/{name}", self.resource)
        app.on_response_prepare.append(self._robot_run)
        return app

    async def _robot_run(self, request: web.Request, response: web.StreamResponse) -> None:
        response.headers["X-Morduc-Robot"] = self.run

    async def safety(self, request: web.Request) -> web.Response:
        self.requests.append((request.path, request.headers.copy()))
        if self.safety_view is None:
            return web.Response(status=404, text="no /safety.json here\n")
        return web.json_response(self.safety_view)

    async def camera(self, request: web.Request) -> web.StreamResponse:
        if request.path in self.endless:
            return await self._endless(request)
        if self.camera_model is not None:
            return web.Response(text=self.camera_model, content_type="application/json")
        return web.Response(status=404, text="no camera model\n")

    async def _endless(self, request: web.Request) -> web.StreamResponse:
        """A JSON document that never ends (``[[[[...`` for as long as it is read)."""
        response = web.StreamResponse(headers={"Content-Type": "application/json"})
        await response.prepare(request)
        chunk = b"[" * 65536
        try:
            while True:
                await response.write(chunk)
        except (ConnectionError, RuntimeError):
            pass
        return response

    @property
    def moves(self) -> list[str]:
        """The paths of the move requests received."""
        return [path for path, _ in self.requests if path.count(".") == 2]

    def asked(self, path: str) -> int:
        """How many requests for ``path`` arrived."""
        return sum(1 for asked, _ in self.requests if asked == path)

    def tick(self) -> int:
        return 1000 + self.frame() * round(1000 / self.fps)

    def frame(self) -> int:
        return int((asyncio.get_running_loop().time() - self.started) * self.fps)

    async def next_frame(self, etag: str | None) -> None:
        """Hold a request naming the frame of now until the next one (as the robot does)."""
        if etag == f'"{self.tick()}"':
            frame = self.frame()
            wait = (frame + 1) / self.fps - (asyncio.get_running_loop().time() - self.started)
            await asyncio.sleep(max(0.0, wait) + 0.001)

    async def status(self, request: web.Request) -> web.StreamResponse:
        self.requests.append((request.path, request.headers.copy()))
        if request.path in self.endless:
            return await self._endless(request)
        if self.status_raw is not None:
            return web.Response(body=self.status_raw, content_type="application/json")
        if self.status_body is not None:
            return web.Response(text=json.dumps(self.status_body), content_type="application/json")
        return web.json_response(
            {"robot": {"frame_rate_hz": self.fps}, "settings": {"move_rate": self.move_rate}}
        )

    async def resource(self, request: web.Request) -> web.Response:
        self.requests.append((request.path, request.headers.copy()))
        resource = parse_resource(request.path)
        extra: dict[str, str] = {}
        if resource.move is not None:
            if self.answers:
                status, headers = self.answers.pop(0)
                if status != 200:
                    return web.Response(status=status, text=self.refusal_text, headers=headers)
                extra.update(headers)
            if self.verdicts_of_safety and self.safety_view is not None:
                extra.setdefault("X-Morduc-Motion", self.safety_view["moves"][resource.move.value])
            extra.setdefault("X-Morduc-Motion", self.motion)
            if extra["X-Morduc-Motion"] == "ok":
                self.x_mm += 100.0
            await asyncio.sleep(0.01)
        else:
            await self.next_frame(request.headers.get("If-None-Match"))
        tick = self.tick()
        odometry = Odometry(tick, self.x_mm, 0.0, 0.0, 0b11, 280)
        headers = dict(morduc_headers(resource, odometry, self.scan))
        headers.update(extra)
        headers["X-Laser-Age-Ms"] = self.laser_age
        if resource.move is None:
            headers["ETag"] = f'"{tick}"'
        return web.Response(body=self.body or stereo_jpeg(1), headers=headers)


@dataclass
class Console:
    """A console app on a session linked to a fake robot, and a test client of the console."""

    robot: FakeRobot
    session: RobotSession
    client: TestClient[Any, web.Application]
    token: str
    origin: str

    def page_headers(self, **extra: str) -> dict[str, str]:
        """The headers the console's own page sends with a POST."""
        return {"Origin": self.origin, "X-Teleguide-Token": self.token, **extra}

    async def press(self, control: str, **headers: str) -> Any:
        return await self.client.post(
            "/api/control",
            json={"control": control, "cause": f"key {control}"},
            headers=headers or self.page_headers(),
        )

    async def first_frame(self, timeout: float = 10.0) -> None:
        """Wait for a fused frame and a live view."""
        async with asyncio.timeout(timeout):
            while self.session.latest is None or not self.session.liveness().live:
                await asyncio.sleep(0.01)


@asynccontextmanager
async def console_on(
    robot: FakeRobot, writer: FrameWriter | None = None, watching: bool = True, **config: Any
) -> AsyncIterator[Console]:
    """A console linked to ``robot``, with a page token already issued and (``watching``)
    a page open, so that every camera frame is fetched and fused."""
    robot_server = TestServer(robot.app(), host="127.0.0.1")
    await robot_server.start_server()
    try:
        settings = TeleguideConfig(url=str(robot_server.make_url("")).rstrip("/"), **config)
        session = RobotSession(settings, writer, notice=lambda text: None)
        await session.start()
        client = TestClient(TestServer(make_app(session), host="127.0.0.1"))
        await client.start_server()
        try:
            page = await client.get("/")
            match = TOKEN_META.search(await page.text())
            assert match is not None
            origin = f"http://127.0.0.1:{client.port}"
            with session.watching() if watching else contextlib.nullcontext():
                console = Console(robot, session, client, match[1], origin)
                if watching:
                    await console.first_frame()
                yield console
        finally:
            await client.close()
            await session.stop()
    finally:
        await robot_server.close()
