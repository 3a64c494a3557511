"""Safety stop, who may move, the move rate limit, and fuzzing requests: never a 500."""

from __future__ import annotations

import asyncio
import string
import time
from collections import deque
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData
from protocol.resources import Move
from server.app import STATE, make_app
from server.config import ServerSettings, load_settings
from server.laser_rig import LaserRig
from server.robot import Robot
from server.safety import (
    MotionGate,
    MotionVerdict,
    PosedScan,
    RangeScan,
    laser_points,
    nearest_in_path,
    path_clearance,
)
from server.sim.robot import RobotSpec, SimRobot
from server.sim.scene import Pose
from server.sim.sources import SimDrive, open_sim
from server.sources.base import DriveState, LaserReading, LaserSource

from .conftest import MakeClient

Client = TestClient[Any, web.Application]


SETTINGS = load_settings(safety_stop_mm=300.0, path_margin_mm=100.0)
GATE = MotionGate(SETTINGS)
BASE = RobotSpec().geometry  # radius 250 mm, step 100 mm, 16 bumpers
HERE = DriveState(0.0, 0.0, 0.0, 0)
CLEAR = [NO_RETURN] * LASER_SAMPLES
NOISE_MM = 40.0
"""The simulated laser's noise: three sigmas of 10 mm and its 10 mm resolution."""


def scan(samples: list[int], stamp: float = 0.0) -> RangeScan:
    return RangeScan.from_laser_data(LaserData(tuple(samples)), stamp, "test")


def verdict(
    samples: list[int],
    move: Move = Move.FORWARD,
    *,
    taken: DriveState = HERE,
    now: DriveState | None = None,
    age_ms: float = 10.0,
) -> MotionVerdict:
    posed = [PosedScan(scan(samples), taken)]
    return GATE.check(move, posed, now or taken, BASE, ages_ms=[age_ms])


def test_clear_path_allows_forward() -> None:
    assert verdict(CLEAR) == MotionVerdict(True)
    assert verdict(CLEAR).header() == "ok"


def test_obstacle_ahead_refuses_forward_with_its_distance_from_the_hull() -> None:
    samples = list(CLEAR)
    samples[90] = 500
    refused = verdict(samples)
    assert not refused.allowed
    assert refused.header() == "refused obstacle 250"  # 500 mm from the centre, 250 from the hull
    for move in (Move.BACKWARD, Move.LEFT, Move.RIGHT):
        assert verdict(samples, move).allowed


def test_the_stop_is_measured_from_the_hull_after_the_step() -> None:
    # radius 250 + step 100 + stop 300: a return straight ahead refuses below 650 mm
    samples = list(CLEAR)
    samples[90] = 650
    assert verdict(samples).allowed
    samples[90] = 640
    assert verdict(samples).header() == "refused obstacle 390"


def test_obstacle_beside_the_path_does_not_refuse() -> None:
    samples = list(CLEAR)
    samples[10] = 2000  # 1970 mm to the right, 347 mm ahead: beside the path
    samples[90] = 1000
    assert verdict(samples).allowed


def test_swept_path_geometry() -> None:
    ranges = np.full(LASER_SAMPLES, np.nan)
    ranges[60] = 500.0  # 250 mm right, 433 mm ahead: inside a 350 mm half-width path
    ahead, left = laser_points(ranges)
    assert (ahead[60], left[60]) == (pytest.approx(433.0, abs=1.0), pytest.approx(-250.0))
    clearance = path_clearance(ahead, left, BASE, 350.0)
    # from the centre one step on (333, -250): 416.5 mm, less the 250 mm radius
    assert clearance[60] == pytest.approx(166.5, abs=1.0)
    assert nearest_in_path(ahead, left, BASE, 350.0, 300.0) == pytest.approx(250.0, abs=1.0)
    assert nearest_in_path(ahead, left, BASE, 200.0, 300.0) is None
    assert nearest_in_path(ahead, left, BASE, 350.0, 150.0) is None


def test_the_scan_is_carried_by_odometry_to_where_the_robot_is_now() -> None:
    samples = list(CLEAR)
    samples[90] = 1500
    assert verdict(samples).allowed
    moved_on = DriveState(900.0, 0.0, 0.0, 0)  # moves since the scan: 600 mm left ahead
    assert verdict(samples, now=moved_on).header() == "refused obstacle 350"
    turned = DriveState(900.0, 0.0, 90.0, 0)  # turned left since: the obstacle is on the right
    assert verdict(samples, now=turned).allowed
    ahead, left = laser_points(scan(samples).ranges_mm, HERE, turned)
    assert (ahead[90], left[90]) == (pytest.approx(0.0, abs=1e-6), pytest.approx(-600.0))
    bumped = DriveState(0.0, 0.0, 0.0, 1)
    assert verdict(CLEAR, now=bumped).header() == "refused bumper"


def test_bumpers_and_a_stale_or_missing_laser() -> None:
    for bit in (0, 1, 2, 14, 15):  # within 45 degrees of ahead
        assert verdict(CLEAR, now=DriveState(0.0, 0.0, 0.0, 1 << bit)).header() == "refused bumper"
    rear = DriveState(0.0, 0.0, 0.0, 1 << 8)
    assert verdict(CLEAR, now=rear).allowed
    assert verdict(CLEAR, Move.BACKWARD, now=rear).header() == "refused bumper"
    for bit in (6, 10):  # within 45 degrees of behind
        assert not verdict(CLEAR, Move.BACKWARD, now=DriveState(0, 0, 0, 1 << bit)).allowed
    assert verdict(CLEAR, Move.BACKWARD, now=DriveState(0.0, 0.0, 0.0, 1 << 5)).allowed
    assert verdict(CLEAR, Move.LEFT, now=DriveState(0.0, 0.0, 0.0, 0xFFFF)).allowed
    assert verdict(CLEAR, age_ms=501.0).header() == "refused laser stale"
    assert verdict(CLEAR, Move.BACKWARD, age_ms=501.0).allowed
    assert GATE.check(Move.FORWARD, [], HERE, BASE).header() == "refused laser missing"
    one = [PosedScan(scan(CLEAR), HERE)]
    assert GATE.check(Move.FORWARD, one, HERE, BASE, sensors=2).header() == "refused laser missing"


@pytest.mark.parametrize("code", [8184, 8185, 8186, 8187, 8188, 8189, 8190])
def test_error_codes_in_the_path_are_unknown(code: int) -> None:
    dazzled = [code] * LASER_SAMPLES
    assert verdict(dazzled).header() == "refused laser unknown"
    one = list(CLEAR)
    one[90] = code
    assert verdict(one).header() == "refused laser unknown"
    assert verdict(one, Move.LEFT).allowed
    assert verdict(one, Move.BACKWARD).allowed


def test_only_beyond_maximum_and_no_echo_are_free() -> None:
    assert verdict([8183] * LASER_SAMPLES).allowed
    assert verdict([8191] * LASER_SAMPLES).allowed
    # an unknown bearing behind the robot's side, carried there by moves, is out of the path
    samples = list(CLEAR)
    samples[0] = 8190  # straight to the right: its ray never goes ahead of the centre
    assert verdict(samples).allowed


def test_another_sensor_vouches_for_an_unknown_bearing() -> None:
    dazzled = scan([8190] * LASER_SAMPLES)
    clear = scan(CLEAR)
    both = [PosedScan(dazzled, HERE), PosedScan(clear, HERE)]
    assert GATE.check(Move.FORWARD, both, HERE, BASE, sensors=2).allowed
    near = list(CLEAR)
    near[90] = 600
    nearer = [PosedScan(clear, HERE), PosedScan(scan(near), HERE)]
    assert GATE.check(Move.FORWARD, nearer, HERE, BASE, sensors=2).header() == (
        "refused obstacle 350"
    )


def test_too_near_to_measure_refuses_inside_the_path_only() -> None:
    ranges = np.full(LASER_SAMPLES, np.inf)
    near_mm = np.zeros(LASER_SAMPLES)
    ranges[90], near_mm[90] = -np.inf, 590.0
    too_near = RangeScan("stereo", ranges, 0.0, near_mm=near_mm)
    posed = [PosedScan(too_near, HERE)]
    assert GATE.check(Move.FORWARD, posed, HERE, BASE).header() == "refused laser too near"
    ranges = np.full(LASER_SAMPLES, np.inf)
    near_mm = np.zeros(LASER_SAMPLES)
    ranges[0], near_mm[0] = -np.inf, 590.0  # straight to the right: never ahead of the centre
    beside = [PosedScan(RangeScan("stereo", ranges, 0.0, near_mm=near_mm), HERE)]
    assert GATE.check(Move.FORWARD, beside, HERE, BASE).allowed
    # 20 degrees off the right, something within 590 mm may be 30 mm from the hull's side
    ranges[20], near_mm[20] = -np.inf, 590.0
    assert GATE.check(Move.FORWARD, beside, HERE, BASE).header() == "refused laser too near"


def sim_of(client: Client) -> SimRobot:
    drive = client.app[STATE].robot.drive
    assert isinstance(drive, SimDrive)
    return drive.robot


def clearance_mm(sim: SimRobot) -> float:
    """Truth: how far the hull is from the nearest face, whatever its height."""
    return sim._clearance(sim.true_pose)


async def drive_forward(client: Client, limit: int = 60) -> tuple[list[str], list[int]]:
    """Forward steps until one is refused: the motion headers and the bumpers after each."""
    motions: list[str] = []
    bumpers: list[int] = []
    sim = sim_of(client)
    for _ in range(limit):
        response = await client.get("/datilaserandimg.fow.jpg")
        assert response.status == 200
        motions.append(response.headers["X-Morduc-Motion"])
        bumpers.append(sim.bumpers())
        if motions[-1].startswith("refused"):
            break
    return motions, bumpers


async def fresh_snapshot(client: Client) -> None:
    """Wait for a snapshot taken after now (after a teleport, say)."""
    robot = client.app[STATE].robot
    await robot.wait_snapshot(newer_than=time.monotonic())


async def test_default_settings_stop_before_the_wall_measured_from_the_hull(
    make_client: MakeClient,
) -> None:
    # attack: a step allowed with the centre 336 mm from a wall ran into it on the next one
    client = await make_client(scene="corridor", move_rate=1000.0)
    sim = sim_of(client)
    sim.move_to(Pose(x_mm=13800.0, y_mm=0.0, theta_deg=0.0))  # 1.2 m from the east wall
    await fresh_snapshot(client)
    motions, bumpers = await drive_forward(client)
    assert motions[-1].startswith("refused obstacle"), motions
    assert set(motions[:-1]) == {"ok"} and not any(bumpers)
    assert clearance_mm(sim) >= 300.0 - NOISE_MM
    kind, distance = motions[-1].split()[1:]
    assert kind == "obstacle" and 300 <= int(distance) < 400 + NOISE_MM  # less than a step more
    again = await client.get("/stereo.fow.jpg")
    assert again.headers["X-Morduc-Motion"].startswith("refused obstacle")
    back = await client.get("/stereo.bak.jpg")
    assert back.headers["X-Morduc-Motion"] == "ok"


async def test_stereo_up_close_is_too_near_not_free(make_client: MakeClient) -> None:
    # attack: below ~0.58 m the stereo scan said 8186 ahead and the check took it as free
    client = await make_client(scene="corridor", laser="stereo", move_rate=1000.0)
    sim = sim_of(client)
    status = await (await client.get("/status.json")).json()
    assert status["robot"]["laser"]["stereo_min_range_mm"] == 486  # 384.4 px * 120 mm / 95
    for centre_to_wall in (535.0, 436.0, 336.0):
        sim.move_to(Pose(x_mm=15000.0 - centre_to_wall, y_mm=0.0, theta_deg=0.0))
        await fresh_snapshot(client)
        motion = (await client.get("/laser.fow.txt")).headers["X-Morduc-Motion"]
        assert motion.startswith("refused"), centre_to_wall
        if centre_to_wall > 400.0:  # nearer, beyond twice the disparities, nothing matches
            assert motion == "refused laser too near", centre_to_wall
        assert sim.true_pose.x_mm == 15000.0 - centre_to_wall
    scan = await (await client.get("/scan.json?source=stereo")).json()
    assert "-Infinity" in scan["ranges"]


async def test_stereo_stops_short_of_the_wall(make_client: MakeClient) -> None:
    client = await make_client(scene="corridor", laser="stereo", move_rate=1000.0)
    sim = sim_of(client)
    sim.move_to(Pose(x_mm=13600.0, y_mm=0.0, theta_deg=0.0))
    await fresh_snapshot(client)
    motions, bumpers = await drive_forward(client)
    assert motions[-1].startswith("refused"), motions
    assert not any(bumpers) and clearance_mm(sim) >= 300.0 - NOISE_MM


class DazzledLaser(LaserSource):
    """Every sample one LMS200 code, measured now."""

    name = "dazzled"

    def __init__(self, code: int) -> None:
        self.code = code

    def read(self) -> LaserReading:
        return LaserReading(LaserData((self.code,) * LASER_SAMPLES), time.monotonic())


class DelayedLaser(LaserSource):
    """The simulator's scans delivered ``delay_s`` after they were measured, stamped then."""

    name = "delayed"

    def __init__(self, sim: SimRobot, delay_s: float) -> None:
        self.sim, self.delay_s = sim, delay_s
        self.pending: deque[LaserReading] = deque()
        self.delivered: LaserReading | None = None

    def read(self) -> LaserReading | None:
        now = time.monotonic()
        self.pending.append(LaserReading(self.sim.laser_scan(), now))
        while self.pending and self.pending[0].stamp <= now - self.delay_s:
            self.delivered = self.pending.popleft()
        return self.delivered


def scripted_robot(
    laser: Callable[[SimRobot], LaserSource], scene: str = "corridor"
) -> Callable[[ServerSettings], Awaitable[Robot]]:
    async def factory(settings: ServerSettings) -> Robot:
        rig = open_sim(scene, fps=settings.fps)
        return Robot(
            rig.camera,
            rig.drive,
            LaserRig("primary", laser(rig.robot)),
            laser_max_age_ms=settings.laser_max_age_ms,
        )

    return factory


@pytest.mark.parametrize("code", [8190, 8186, 8189])
async def test_error_codes_are_not_free_space(aiohttp_client: Any, code: int) -> None:
    # attack: with every sample 8190 (dazzle), 40 forward steps in a row were allowed
    settings = load_settings(move_rate=1000.0)
    client = await aiohttp_client(make_app(settings, scripted_robot(lambda _: DazzledLaser(code))))
    for _ in range(3):
        response = await client.get("/laser.fow.txt")
        assert response.headers["X-Morduc-Motion"] == "refused laser unknown"
    assert sim_of(client).true_pose.x_mm == 0.0
    assert (await client.get("/laser.lft.txt")).headers["X-Morduc-Motion"] == "ok"


async def test_a_delayed_scan_is_carried_from_the_pose_it_was_measured_at(
    aiohttp_client: Any,
) -> None:
    # attack: with 250 ms of delivery delay the robot stopped 536 mm from the wall, 700 stop
    settings = load_settings(move_rate=1000.0, safety_stop_mm=450.0, laser_max_age_ms=2000.0)
    app = make_app(settings, scripted_robot(lambda sim: DelayedLaser(sim, 0.4)))
    client = await aiohttp_client(app)
    sim = sim_of(client)
    sim.move_to(Pose(x_mm=13000.0, y_mm=0.0, theta_deg=0.0))
    await asyncio.sleep(0.5)  # the scans delivered now were measured after the teleport
    motions, bumpers = await drive_forward(client)
    assert motions[-1].startswith("refused obstacle"), motions
    assert not any(bumpers)
    assert 450.0 - NOISE_MM <= clearance_mm(sim) <= 450.0 + 100.0 + NOISE_MM


async def test_backward_into_a_wall_is_refused_by_the_rear_bumpers(
    make_client: MakeClient,
) -> None:
    # attack: bak into a wall answered ok though the robot did not move
    client = await make_client(scene="corridor", move_rate=1000.0)
    sim = sim_of(client)
    motions = []
    for _ in range(12):  # the west wall is 1 m behind the centre: 7.5 steps
        response = await client.get("/laser.bak.txt")
        motions.append(response.headers["X-Morduc-Motion"])
    assert motions[:8] == ["ok"] * 8
    assert set(motions[8:]) == {"refused bumper"}
    assert sim.true_pose.x_mm == pytest.approx(-750.0, abs=0.6)
    assert (await client.get("/laser.fow.txt")).headers["X-Morduc-Motion"] == "ok"


async def test_a_step_that_does_not_move_is_blocked(make_client: MakeClient) -> None:
    client = await make_client(scene="corridor", move_rate=1000.0)
    sim = sim_of(client)
    # touching the south wall on the right, 80 degrees from behind: no rear bumper pressed
    sim.move_to(Pose(x_mm=2000.0, y_mm=-750.0, theta_deg=10.0))
    await fresh_snapshot(client)
    response = await client.get("/laser.bak.txt")
    assert response.headers["X-Morduc-Motion"] == "blocked"
    assert sim.true_pose.x_mm == 2000.0
    assert (await client.get("/laser.lft.txt")).headers["X-Morduc-Motion"] == "ok"


LOW_LASER_SCENE = """
description = "a box between the camera and a laser mounted high"
[rig]
camera_height_mm = 1000.0
laser_height_mm = 1200.0
[start]
x_mm = 0.0
y_mm = 0.0
theta_deg = 0.0
[floor]
min_mm = [-1000.0, -1500.0]
max_mm = [4000.0, 1500.0]
[[walls]]
start_mm = [4000.0, -1500.0]
end_mm = [4000.0, 1500.0]
height_mm = 2600.0
texture = { seed = 4, contrast = 55.0, feature_mm = 300.0 }
[[boxes]]
centre_mm = [1800.0, 0.0]
size_mm = [400.0, 1200.0]
height_mm = 1100.0
texture = { seed = 9, contrast = 55.0, feature_mm = 150.0 }
"""


@pytest.mark.parametrize("laser", ["both", "fused"])
async def test_both_sensors_stop_for_a_box_below_the_laser_plane(
    make_client: MakeClient, tmp_path: Path, laser: str
) -> None:
    # attack: boxes below the laser plane were invisible; the stereo head sees them
    scene = tmp_path / "low.toml"
    scene.write_text(LOW_LASER_SCENE)
    client = await make_client(scene=str(scene), laser=laser, move_rate=1000.0)
    motions, bumpers = await drive_forward(client)
    assert motions[-1].startswith("refused"), motions
    assert not any(bumpers)
    assert clearance_mm(sim_of(client)) >= 300.0 - NOISE_MM


async def test_head_never_moves(make_client: MakeClient) -> None:
    # attack: curl -I .../datilaserandimg.fow.jpg moved the robot 100 mm
    client = await make_client(scene="empty", move_rate=1000.0)
    for name in ("datilaserandimg.fow.jpg", "stereo.bak.jpg", "laser.lft.txt"):
        response = await client.head("/" + name)
        assert response.status == 405
        assert response.headers["Allow"] == "GET"
    assert sim_of(client).true_pose == Pose(x_mm=0.0, y_mm=0.0, theta_deg=0.0)
    assert (await client.head("/datilaserandimg.jpg")).status == 200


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


def test_a_morduc_scan_reads_its_codes_and_shares_read_only_defaults() -> None:
    samples = [1500] * LASER_SAMPLES
    samples[10], samples[20] = NO_RETURN, 8186  # nothing within range; a code the stop cannot read
    scan = RangeScan.from_laser_data(LaserData(tuple(samples)), 1.0, "lms200")
    other = RangeScan.from_laser_data(LaserData((1500,) * LASER_SAMPLES), 2.0, "lms200")
    assert scan.ranges_mm[10] == np.inf and np.isnan(scan.ranges_mm[20])
    assert np.isfinite(np.delete(scan.ranges_mm, [10, 20])).all()
    assert np.isfinite(other.ranges_mm).all()
    # Every scan without its own near distances or view shares one copy, which no one may
    # write: a write through one scan would have changed every other.
    assert scan.near_mm is other.near_mm and scan.seen is other.seen
    with pytest.raises(ValueError, match="read-only"):
        scan.near_mm[0] = 100.0
    with pytest.raises(ValueError, match="read-only"):
        scan.seen[0] = False
    assert not other.near_mm.any() and other.seen.all()
