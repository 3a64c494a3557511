"""Demand-driven capture: nobody asking means no frames and no encodes, the laser read on."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from protocol.headers import parse_server_header
from server.app import STATE
from server.laser_rig import LaserRig
from server.robot import MAX_ENCODES, Robot, Snapshot, UnavailableError
from server.sources.base import StereoFrame
from server.views import View

from .conftest import MakeClient
from .test_server_robot import FRAME, CountingDrive, ScriptedCamera, ScriptedLaser

Client = TestClient[Any, web.Application]
Rig = tuple[Robot, ScriptedCamera, ScriptedLaser]


class FreshCamera(ScriptedCamera):
    """A new image object every frame, like a real camera."""

    def read(self) -> StereoFrame:
        frame = super().read()
        return StereoFrame(frame.image.copy(), frame.stamp)


async def until_idle(robot: Robot) -> None:
    deadline = time.monotonic() + 10.0
    while robot.capturing or robot.demand.wanted():
        assert time.monotonic() < deadline, "capture never went idle"
        await asyncio.sleep(0.02)


@pytest.fixture
async def rig() -> AsyncIterator[Rig]:
    camera, laser = ScriptedCamera(), ScriptedLaser()
    laser.period_s = 0.01
    robot = Robot(camera, CountingDrive(), LaserRig("primary", laser))
    robot.demand.linger_s = 0.1
    await robot.start()
    yield robot, camera, laser
    await robot.stop()


async def test_nobody_asking_takes_no_frames_but_the_laser_is_still_read(rig: Rig) -> None:
    robot, camera, _ = rig
    await until_idle(robot)
    reads, counters = camera.reads, robot.counter_values()
    await asyncio.sleep(0.3)
    after = robot.counter_values()
    assert camera.reads == reads
    assert after["frames"] == counters["frames"]
    assert after.get("jpeg_encodes", 0) == counters.get("jpeg_encodes", 0) == 0
    assert after["laser_reads"] >= counters["laser_reads"] + 3
    status = robot.status()
    assert status["capturing"] is False
    # the laser's age is its own, not the age it had in the last snapshot before the sleep
    assert robot.latest is not None
    assert 0 <= status["laser"]["age_ms"] < (time.monotonic() - robot.latest.taken) * 1000.0


async def test_the_first_ask_after_idle_wakes_capture_for_a_fresh_frame(rig: Rig) -> None:
    robot, _, laser = rig
    laser.period_s = 60.0  # the idle loop's own timer would not wake it in this test
    await until_idle(robot)
    before = robot.latest
    assert before is not None
    asked, tick = time.monotonic(), robot.tick_count_ms()
    snapshot = await robot.wait_snapshot(timeout=5.0)
    assert snapshot.seq > before.seq and snapshot.frame is not None
    assert snapshot.taken >= asked and snapshot.tick_count_ms >= tick
    assert snapshot.laser_age_ms is not None
    assert snapshot.laser_age_ms <= (time.monotonic() - asked) * 1000.0
    assert robot.capturing


async def test_frames_are_encoded_when_asked_for_once_and_reused_for_the_same_image(
    rig: Rig,
) -> None:
    robot, _, _ = rig
    first = await robot.wait_snapshot()
    later = await robot.wait_snapshot(after_seq=first.seq + 3)
    assert robot.counter_values().get("jpeg_encodes", 0) == 0  # captured, never asked for
    jpegs = await asyncio.gather(*(robot.view_jpeg(later, "stereo") for _ in range(5)))
    assert len(set(jpegs)) == 1 and robot.counters["jpeg_encodes"] == 1
    # the scripted camera gives the same image object every frame: its JPEG is reused
    newer = await robot.wait_snapshot(after_seq=later.seq)
    assert newer.frame is not None and newer.frame.image is FRAME
    assert await robot.view_jpeg(newer, "stereo") is jpegs[0]
    assert robot.counters["jpeg_encodes"] == 1 and robot.counters["jpeg_reuses"] == 1
    # a laser view changes with every scan: one encode per snapshot asked for
    await robot.view_jpeg(later, "laser")
    await robot.view_jpeg(newer, "laser")
    await robot.view_jpeg(newer, "laser")
    assert robot.counters["jpeg_encodes_laser"] == 2


async def test_a_camera_giving_new_images_is_encoded_per_frame_asked_for() -> None:
    camera = FreshCamera()
    robot = Robot(camera, CountingDrive(), LaserRig("primary", ScriptedLaser()))
    await robot.start()
    try:
        a = await robot.wait_snapshot()
        b = await robot.wait_snapshot(after_seq=a.seq)
        assert a.frame is not None and b.frame is not None
        np.testing.assert_array_equal(a.frame.image, b.frame.image)
        await robot.view_jpeg(a, "stereo")
        await robot.view_jpeg(b, "stereo")
        assert robot.counters["jpeg_encodes"] == 2
        assert "jpeg_reuses" not in robot.counters
    finally:
        await robot.stop()


async def status(client: Client) -> dict[str, Any]:
    response = await client.get("/status.json")
    data: dict[str, Any] = json.loads(await response.text())
    return data


async def stereo(client: Client, path: str = "/stereo.jpg") -> tuple[int, bytes]:
    response = await client.get(path)
    assert response.status == 200, await response.text()
    odometry = parse_server_header(response.headers["Server"])
    return odometry.tick_count_ms, await response.read()


@pytest.fixture
async def sim_client(make_client: MakeClient) -> Client:
    client = await make_client(scene="lab", width=160, height=120)
    robot = client.server.app[STATE].robot
    robot.demand.linger_s = 0.2
    return client


async def test_an_idle_server_encodes_nothing_and_answers_the_next_request_fresh(
    sim_client: Client,
) -> None:
    robot = sim_client.server.app[STATE].robot
    _, first_jpeg = await stereo(sim_client)
    await until_idle(robot)
    idle = await status(sim_client)  # /status.json does not ask for frames
    await asyncio.sleep(0.4)
    still = await status(sim_client)
    assert still["robot"]["capturing"] is False
    for name in ("frames", "jpeg_encodes"):
        assert still["robot"]["counters"][name] == idle["robot"]["counters"][name]
    assert still["robot"]["camera"]["device"] == idle["robot"]["camera"]["device"]
    assert still["robot"]["counters"]["laser_reads"] > idle["robot"]["counters"]["laser_reads"]
    tick, jpeg = await stereo(sim_client)
    assert tick >= still["robot"]["tick_count_ms"]  # a frame taken after the request
    # the robot stood still: the same image, so the same JPEG and no encode
    assert jpeg == first_jpeg
    after = await status(sim_client)
    assert after["robot"]["counters"]["jpeg_encodes"] == idle["robot"]["counters"]["jpeg_encodes"]


async def test_a_moved_sim_robot_renders_anew_a_standing_one_does_not(
    sim_client: Client,
) -> None:
    await stereo(sim_client)
    start = (await status(sim_client))["robot"]
    _, standing = await stereo(sim_client)
    again = (await status(sim_client))["robot"]
    assert again["camera"]["device"]["renders"] == start["camera"]["device"]["renders"]
    assert again["counters"]["jpeg_encodes"] == start["counters"]["jpeg_encodes"]
    _, turned = await stereo(sim_client, "/stereo.lft.jpg")
    moved = (await status(sim_client))["robot"]
    assert turned != standing
    assert moved["camera"]["device"]["renders"] == start["camera"]["device"]["renders"] + 1
    assert moved["counters"]["jpeg_encodes"] == start["counters"]["jpeg_encodes"] + 1


async def test_capture_waits_while_encodes_pile_up_instead_of_queueing_more() -> None:
    camera = FreshCamera()
    robot = Robot(camera, CountingDrive(), LaserRig("primary", ScriptedLaser()))
    release = threading.Event()
    encode = robot.encoder.render

    def blocked(snapshot: Snapshot, view: View) -> bytes:
        release.wait(10.0)
        return encode(snapshot, view)

    robot.encoder.render = blocked  # type: ignore[method-assign]
    await robot.start()
    try:
        pending: list[asyncio.Task[bytes]] = []
        seq = 0
        with pytest.raises(UnavailableError):
            while True:  # one encode asked for per new frame, none of them can finish
                snapshot = await robot.wait_snapshot(after_seq=seq, timeout=1.0)
                seq = snapshot.seq
                pending.append(asyncio.create_task(robot.view_jpeg(snapshot, "stereo")))
                await asyncio.sleep(0)
        # the loop stopped taking frames (one capture may have been under way already)
        assert MAX_ENCODES + 1 <= len(pending) <= MAX_ENCODES + 2
        release.set()
        jpegs = await asyncio.gather(*pending)
        assert all(j.startswith(b"\xff\xd8") for j in jpegs)
        assert (await robot.wait_snapshot(after_seq=seq, timeout=5.0)).seq > seq
    finally:
        release.set()
        await robot.stop()
