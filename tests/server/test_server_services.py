"""Every Morduc service with and without each move, 404/405, HEAD, concurrency, raw bytes."""

from __future__ import annotations

import asyncio
import json
import math
import time
from typing import Any

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from protocol.headers import LASER_SAMPLES, parse_data_header, parse_server_header
from protocol.reply import MorducReply, ReplyReader
from protocol.resources import Extension, Move, Service, all_resources, build_resource

from .conftest import MakeClient

Client = TestClient[Any, web.Application]


async def fetch(client: Client, path: str) -> MorducReply:
    response = await client.get(path)
    body = await response.read()
    headers = tuple(response.headers.items())
    return MorducReply(response.status, response.reason or "", headers, body)


@pytest.fixture
async def client(make_client: MakeClient) -> Client:
    return await make_client(scene="lab", move_rate=1000.0)


async def test_every_resource_and_move(client: Client) -> None:
    for resource in all_resources():
        if resource.service is Service.STEREOLASER:
            continue
        reply = await fetch(client, build_resource(resource))
        assert reply.status == 200, (resource.name, reply.body[:200])
        reply.check(resource)
        assert reply.header("X-Morduc-Resource") == resource.name
        if resource.parts.odometry:
            assert reply.odometry is not None
        if resource.parts.laser_data:
            assert reply.laser is not None
            assert len(reply.laser.samples) == LASER_SAMPLES
            assert reply.header("X-Laser-Age-Ms") is not None
        else:
            assert reply.header("Data") is None
        if resource.extension is Extension.TXT:
            assert reply.content_type == "text/plain"
            assert reply.laser == parse_data_header(reply.body.decode())


async def test_moves_change_odometry_like_the_protocol_says(make_client: MakeClient) -> None:
    client = await make_client(scene="empty")
    start = (await fetch(client, "/stereo.jpg")).odometry
    assert start is not None
    forward = (await fetch(client, "/stereo.fow.jpg")).odometry
    assert forward is not None and forward.x_mm is not None and start.x_mm is not None
    assert forward.x_mm - start.x_mm == pytest.approx(100.0, abs=5.0)
    left = (await fetch(client, "/stereo.lft.jpg")).odometry
    assert left is not None
    assert left.theta_deg - forward.theta_deg == pytest.approx(10.0, abs=1.0)
    right = (await fetch(client, "/stereo.RGH.jpg")).odometry
    assert right is not None
    assert right.theta_deg == pytest.approx(forward.theta_deg, abs=1.0)
    back = (await fetch(client, "/stereo.bak.jpg")).odometry
    assert back is not None and back.x_mm is not None
    assert back.x_mm == pytest.approx(start.x_mm, abs=5.0)
    assert back.tick_count_ms > start.tick_count_ms


async def test_reply_shows_the_robot_after_its_move(make_client: MakeClient) -> None:
    client = await make_client(scene="corridor")
    before = await fetch(client, "/laser.txt")
    after = await fetch(client, "/datilaserandimg.fow.jpg")
    assert before.laser is not None and after.laser is not None
    ahead_before, ahead_after = before.laser.samples[90], after.laser.samples[90]
    if ahead_before < 8000:
        assert ahead_after == pytest.approx(ahead_before - 100, abs=60)


@pytest.mark.parametrize(
    ("path", "named"),
    [
        ("/camera.jpg", "unknown service 'camera'"),
        ("/stereo.up.jpg", "unknown move 'up'"),
        ("/stereo.png", "unknown extension 'png'"),
        ("/stereo.txt", "no resource stereo.txt"),
        ("/a/stereo.jpg", "no such resource '/a/stereo.jpg'"),
        ("/%2e%2e/etc/passwd", "etc/passwd"),
        ("/pyproject.toml", "unknown service"),
    ],
)
async def test_404_bodies_name_the_problem_and_the_forms(
    client: Client, path: str, named: str
) -> None:
    response = await client.get(path)
    assert response.status == 404
    assert response.content_type == "text/plain"
    body = await response.text()
    assert named in body
    assert "datilaserandimg.jpg" in body and "fow" in body


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH"])
async def test_other_methods_are_405(client: Client, method: str) -> None:
    response = await client.request(method, "/stereo.fow.jpg")
    assert response.status == 405
    assert response.content_type == "text/plain"
    assert "GET" in response.headers["Allow"]
    assert f"method {method} not allowed" in await response.text()


@pytest.mark.parametrize("path", ["/", "/status.json", "/scan.json", "/laser.txt"])
async def test_a_path_served_to_get_is_405_to_post_naming_get(client: Client, path: str) -> None:
    response = await client.post(path)
    assert response.status == 405
    assert response.content_type == "text/plain"
    assert response.headers["Allow"] == "GET, HEAD"
    assert "method POST not allowed here; use GET, HEAD" in await response.text()


async def test_a_path_no_route_serves_is_404_to_every_method(client: Client) -> None:
    for method in ("GET", "POST", "DELETE"):
        response = await client.request(method, "/a/stereo.jpg")
        assert response.status == 404, method
        assert "no such resource '/a/stereo.jpg'" in await response.text()


async def test_head_has_headers_and_no_body(client: Client) -> None:
    got = await client.get("/datilaserandimg.jpg")
    head = await client.head("/datilaserandimg.jpg")
    assert head.status == 200
    assert await head.read() == b""
    assert int(head.headers["Content-Length"]) > 1000
    assert head.headers["Content-Type"] == got.headers["Content-Type"]
    assert parse_server_header(head.headers["Server"]).collisions == 0
    assert len(parse_data_header(head.headers["Data"]).samples) == LASER_SAMPLES


async def test_concurrent_readers_during_moves(make_client: MakeClient) -> None:
    client = await make_client(scene="empty", move_rate=100.0)
    start = (await fetch(client, "/stereo.jpg")).odometry
    assert start is not None and start.x_mm is not None
    reads = [fetch(client, "/datilaserandimg.jpg") for _ in range(24)]
    moves = [fetch(client, "/laser.fow.txt") for _ in range(4)]
    replies = await asyncio.gather(*reads, *moves)
    assert all(r.status == 200 for r in replies)
    end = (await fetch(client, "/stereo.jpg")).odometry
    assert end is not None and end.x_mm is not None
    assert end.x_mm - start.x_mm == pytest.approx(400.0, abs=20.0)


async def test_one_encode_per_frame_not_per_request(client: Client) -> None:
    await asyncio.gather(*(fetch(client, "/datilaserandimg.jpg") for _ in range(60)))
    status = json.loads(await (await client.get("/status.json")).text())
    counters = status["robot"]["counters"]
    assert counters["jpeg_encodes"] <= counters["frames"]
    assert status["http"]["replies"] >= 60


async def test_thesis_request_bytes_over_a_raw_socket(client: Client) -> None:
    host, port = client.server.host, client.server.port
    reader, writer = await asyncio.open_connection(host, port)
    writer.write(
        b"GET /datilaserandImg.fow.jpg HTTP/1.1\r\n"
        + f"Host: {host}\r\n".encode()
        + b"User-agent: MorducTeleGuide/0.1\r\n\r\n"
    )
    await writer.drain()
    replies = ReplyReader()
    reply = None
    while reply is None:
        chunk = await asyncio.wait_for(reader.read(65536), 5.0)
        assert chunk, "server closed before a whole reply"
        replies.feed(chunk)
        reply = replies.next_reply()
    writer.close()
    await writer.wait_closed()
    assert reply.status == 200
    head = [name for name, _ in reply.headers]
    assert head.index("Server") < head.index("Data") < head.index("Content-Type")
    odometry = reply.odometry
    assert odometry is not None and odometry.x_mm is not None and odometry.x_mm > 50
    assert reply.laser is not None
    assert reply.image is not None and reply.image.startswith(b"\xff\xd8")


async def test_mjpeg_stream_part_by_part(client: Client) -> None:
    response = await client.get("/stream.mjpg?view=left")
    assert response.status == 200
    assert response.headers["Content-Type"] == "multipart/x-mixed-replace; boundary=morducframe"
    content = response.content
    assert await content.readline() == b"--morducframe\r\n"
    for _ in range(3):
        headers: dict[str, str] = {}
        while (line := await content.readline()) != b"\r\n":
            name, _, value = line.decode().partition(":")
            headers[name.lower()] = value.strip()
        assert headers["content-type"] == "image/jpeg"
        jpeg = await content.readexactly(int(headers["content-length"]))
        assert jpeg.startswith(b"\xff\xd8") and jpeg.endswith(b"\xff\xd9")
        assert await content.readline() == b"\r\n"
        assert await content.readline() == b"--morducframe\r\n"
    response.close()


async def test_mjpeg_unknown_view_is_400(client: Client) -> None:
    response = await client.get("/stream.mjpg?view=thermal")
    assert response.status == 400
    assert "unknown view 'thermal'" in await response.text()


async def test_scan_json_is_a_laserscan_in_metres(client: Client) -> None:
    laser = (await fetch(client, "/laser.txt")).laser
    assert laser is not None
    response = await client.get("/scan.json")
    assert response.status == 200
    scan = json.loads(await response.text())
    assert scan["angle_min"] == pytest.approx(-math.pi / 2)
    assert scan["angle_max"] == pytest.approx(math.pi / 2)
    assert len(scan["ranges"]) == LASER_SAMPLES
    finite = [r for r in scan["ranges"] if isinstance(r, float) and math.isfinite(r)]
    assert finite and all(0.0 < r < 8.2 for r in finite)
    bad = await client.get("/scan.json?source=sonar")
    assert bad.status == 400
    assert "unknown scan source 'sonar'" in await bad.text()
    stereo = await client.get("/scan.json?source=stereo")
    assert stereo.status == 503
    assert "--laser" in await stereo.text()


async def test_scan_json_has_a_header_and_intensities_and_its_503_a_retry_after(
    client: Client,
) -> None:
    before = time.time()
    scan = json.loads(await (await client.get("/scan.json")).text())
    header = scan["header"]
    assert header["frame_id"] == "laser"
    stamp = header["stamp"]["sec"] + header["stamp"]["nanosec"] / 1e9
    assert 0 <= header["stamp"]["nanosec"] < 1_000_000_000
    assert before - 2.0 < stamp <= time.time()  # measured within the last frames, not later
    assert scan["intensities"] == []
    assert next(iter(scan)) == "header"  # the message's field order
    stereo = await client.get("/scan.json?source=stereo")
    assert stereo.status == 503 and stereo.headers["Retry-After"] == "1"


async def test_scan_json_is_built_once_per_snapshot(
    client: Client, monkeypatch: pytest.MonkeyPatch
) -> None:
    from server.app import STATE
    from server.robot import Snapshot

    robot = client.app[STATE].robot
    snapshot = await robot.wait_snapshot()

    async def still(*args: Any, **kwargs: Any) -> Snapshot:
        return snapshot  # hold the frame still: every request below answers from it

    monkeypatch.setattr(robot, "wait_snapshot", still)
    bodies = [await (await client.get("/scan.json")).read() for _ in range(3)]
    assert bodies[0] == bodies[1] == bodies[2]
    assert snapshot.replies["scan.json?source=laser"][0] == bodies[0]
    response = await client.get("/scan.json")
    assert response.content_type == "application/json" and response.charset == "utf-8"


async def test_status_and_index(client: Client) -> None:
    status = json.loads(await (await client.get("/status.json")).text())
    assert status["robot"]["sources"] == {
        "camera": "sim",
        "laser": "sim",
        "laser_mode": "primary",
        "drive": "sim",
    }
    assert status["robot"]["frame_rate_hz"] >= 0
    assert "move_token" not in status["settings"]
    page = await (await client.get("/")).text()
    for resource in (
        "stereo.jpg",
        "laser.jpg",
        "laserimg.jpg",
        "laser.txt",
        "datilaserandimg.jpg",
        "/stream.mjpg?view=laser",
        "/status.json",
    ):
        assert resource in page


async def test_laser_map_and_laserimg_shapes(client: Client) -> None:
    import cv2
    import numpy as np

    stereo = (await fetch(client, "/stereo.jpg")).image
    laser_map = (await fetch(client, "/laser.jpg")).image
    combined = (await fetch(client, "/laserimg.jpg")).image
    assert stereo is not None and laser_map is not None and combined is not None
    decode = [
        cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
        for b in (stereo, laser_map, combined)
    ]
    h, w2 = decode[0].shape[:2]
    assert decode[1].shape[:2] == (h, w2)
    assert decode[2].shape[:2] == (2 * h, w2)
    top = decode[2][:h].astype(int)
    assert np.abs(top[..., 0] - top[..., 2]).max() < 40, "the image half is grey"


def test_move_enum_covers_the_protocol() -> None:
    assert {m.value for m in Move} == {"fow", "bak", "lft", "rgh"}
