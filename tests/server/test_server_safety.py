"""Safety stop, who may move, the move rate limit, and fuzzing requests: never a 500."""

from __future__ import annotations

import string
from typing import Any

import numpy as np
import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData, parse_server_header
from protocol.resources import Move
from server.config import load_settings
from server.robot import Snapshot
from server.safety import MotionGate, MotionVerdict, laser_points, nearest_in_path
from server.sources.base import DriveState

from .conftest import MakeClient

Client = TestClient[Any, web.Application]


def snapshot(samples: list[int], collisions: int = 0, stale: bool = False) -> Snapshot:
    return Snapshot(
        seq=1, taken=0.0, tick_count_ms=0, frame=None,
        laser=LaserData(tuple(samples)), laser_age_ms=10.0, laser_stale=stale,
        stereo_scan=None, stereo_laser=None, drive=DriveState(0.0, 0.0, 0.0, collisions),
    )


GATE = MotionGate(load_settings(safety_stop_mm=300.0, robot_width_mm=500.0, path_margin_mm=100.0))
CLEAR = [NO_RETURN] * LASER_SAMPLES


def test_clear_path_allows_forward() -> None:
    assert GATE.safe(Move.FORWARD, snapshot(CLEAR)) == MotionVerdict(True)


def test_obstacle_ahead_refuses_forward_with_its_distance() -> None:
    samples = list(CLEAR)
    samples[90] = 250
    verdict = GATE.safe(Move.FORWARD, snapshot(samples))
    assert not verdict.allowed
    assert verdict.header() == "refused obstacle 250"
    for move in (Move.BACKWARD, Move.LEFT, Move.RIGHT):
        assert GATE.safe(move, snapshot(samples)).allowed


def test_obstacle_beside_the_path_does_not_refuse() -> None:
    samples = list(CLEAR)
    samples[10] = 2000  # x = 1970 mm to the right, y = 347 mm ahead: beside the path
    samples[90] = 1000
    assert GATE.safe(Move.FORWARD, snapshot(samples)).allowed


def test_corridor_geometry() -> None:
    ranges = np.full(LASER_SAMPLES, np.nan)
    ranges[60] = 500.0  # 250 mm right, 433 mm ahead: inside a 350 mm half-width corridor
    ahead, left = laser_points(ranges)
    assert (ahead[60], left[60]) == (pytest.approx(433.0, abs=1.0), pytest.approx(-250.0))
    assert nearest_in_path(ahead, left, 350.0) == pytest.approx(433.0, abs=1.0)
    assert nearest_in_path(ahead, left, 200.0) is None


def test_the_scan_is_carried_by_odometry_to_where_the_robot_is_now() -> None:
    samples = list(CLEAR)
    samples[90] = 1000
    seen = snapshot(samples)
    assert GATE.safe(Move.FORWARD, seen).allowed
    moved_on = DriveState(800.0, 0.0, 0.0, 0)  # two moves since the scan: 200 mm left ahead
    verdict = GATE.safe(Move.FORWARD, seen, moved_on)
    assert verdict.header() == "refused obstacle 200"
    turned = DriveState(800.0, 0.0, 90.0, 0)  # turned left since: the obstacle is on the right
    assert GATE.safe(Move.FORWARD, seen, turned).allowed
    ahead, left = laser_points(LaserData(tuple(samples)).ranges_mm(), seen.drive, turned)
    assert (ahead[90], left[90]) == (pytest.approx(0.0, abs=1e-6), pytest.approx(-200.0))
    bumped = DriveState(0.0, 0.0, 0.0, 1)
    assert GATE.safe(Move.FORWARD, snapshot(CLEAR), bumped).header() == "refused bumper"


def test_front_bumper_and_stale_laser_refuse_forward() -> None:
    assert GATE.safe(Move.FORWARD, snapshot(CLEAR, collisions=1)).header() == "refused bumper"
    assert GATE.safe(Move.FORWARD, snapshot(CLEAR, collisions=1 << 15)).reason == "bumper"
    assert GATE.safe(Move.FORWARD, snapshot(CLEAR, collisions=1 << 8)).allowed  # rear bumper
    assert GATE.safe(Move.FORWARD, snapshot(CLEAR, stale=True)).header() == "refused laser stale"
    assert GATE.safe(Move.BACKWARD, snapshot(CLEAR, stale=True)).allowed


async def test_driving_into_a_wall_stops_short(make_client: MakeClient) -> None:
    client = await make_client(scene="corridor", move_rate=1000.0)
    refused = None
    for _ in range(200):
        response = await client.get("/datilaserandimg.fow.jpg")
        assert response.status == 200
        motion = response.headers["X-Morduc-Motion"]
        if motion.startswith("refused"):
            refused = response
            break
        assert motion == "ok"
    assert refused is not None, "200 forward steps and never refused"
    kind, distance = refused.headers["X-Morduc-Motion"].split()[1:]
    assert kind == "obstacle" and int(distance) < 300
    odometry = parse_server_header(refused.headers["Server"])
    again = await client.get("/stereo.fow.jpg")
    assert again.headers["X-Morduc-Motion"].startswith("refused obstacle")
    assert parse_server_header(again.headers["Server"]).x_mm == odometry.x_mm
    back = await client.get("/stereo.bak.jpg")
    assert back.headers["X-Morduc-Motion"] == "ok"
    assert parse_server_header(back.headers["Server"]).collisions == 0


async def test_moves_only_from_allowed_networks(make_client: MakeClient) -> None:
    client = await make_client(allow_move="10.0.0.0/8")
    refused = await client.get("/stereo.fow.jpg")
    assert refused.status == 403
    assert refused.content_type == "text/plain"
    assert "moves are not allowed from 127.0.0.1" in await refused.text()
    assert (await client.get("/stereo.jpg")).status == 200
    assert (await client.get("/laser.txt")).status == 200


async def test_move_token(make_client: MakeClient) -> None:
    client = await make_client(move_token="s3cret")
    no_token = await client.get("/stereo.lft.jpg")
    assert no_token.status == 403
    assert "X-Morduc-Token" in await no_token.text()
    wrong = await client.get("/stereo.lft.jpg", headers={"X-Morduc-Token": "guess"})
    assert wrong.status == 403
    assert (await client.get("/stereo.lft.jpg", headers={"X-Morduc-Token": "s3cret"})).status == 200
    assert (await client.get("/stereo.rgh.jpg?token=s3cret")).status == 200
    assert (await client.get("/stereo.jpg")).status == 200


async def test_move_rate_limit_is_429(make_client: MakeClient) -> None:
    client = await make_client(move_rate=2.0, scene="empty")
    statuses = [(await client.get("/laser.lft.txt")).status for _ in range(6)]
    assert statuses[:2] == [200, 200]
    assert 429 in statuses
    limited = await client.get("/laser.lft.txt")
    assert limited.status == 429
    assert "at most 2 per second" in await limited.text()
    assert limited.headers["Retry-After"] == "1"
    assert (await client.get("/laser.txt")).status == 200


PATH_CHARS = string.ascii_letters + string.digits + "./%?&=-_~"
HEADER_CHARS = string.ascii_letters + string.digits + string.punctuation + " "
ALLOWED_STATUSES = {200, 400, 403, 404, 405, 429, 503}


@pytest.fixture
async def fuzz_client(make_client: MakeClient) -> Client:
    return await make_client(scene="empty", move_rate=1000.0)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    path=st.text(PATH_CHARS, max_size=40),
    method=st.sampled_from(["GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS"]),
    header=st.text(HEADER_CHARS, max_size=30),
)
async def test_fuzzed_requests_never_500(
    fuzz_client: Client, path: str, method: str, header: str
) -> None:
    response = await fuzz_client.request(
        method, "/" + path.lstrip("/"), headers={"X-Morduc-Token": header, "X-Fuzz": header}
    )
    await response.read()
    assert response.status in ALLOWED_STATUSES, (method, path, response.status)
