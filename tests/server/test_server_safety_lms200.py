"""The safety stop over the LMS200 emulator: a slow line and a delivery delay the driver
cannot see, the simulated robot behind both the emulated scanner and the drive."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from server.app import make_app
from server.config import ServerSettings, load_settings
from server.laser_rig import LaserRig
from server.lms200.emulator import LMS200Emulator
from server.lms200.scanner import Faults
from server.lms200.source import LMS200Laser
from server.robot import Robot
from server.sim.scene import Pose
from server.sim.sources import SimRig, open_sim

Client = TestClient[Any, web.Application]
NOISE_MM = 40.0
"""The simulated laser's noise: three sigmas of 10 mm and its 10 mm resolution."""
STEP_MM = 100.0

pytestmark = pytest.mark.timeout(90)


@pytest.fixture
def rig() -> Iterator[SimRig]:
    with open_sim("corridor") as sim:
        sim.robot.move_to(Pose(x_mm=12800.0, y_mm=0.0, theta_deg=0.0))  # 1.95 m from the wall
        yield sim


def robot_over(rig: SimRig, spec: str) -> Callable[[ServerSettings], Awaitable[Robot]]:
    async def factory(settings: ServerSettings) -> Robot:
        laser = await asyncio.to_thread(LMS200Laser.from_spec, spec)
        return Robot(
            rig.camera,
            rig.drive,
            LaserRig("primary", laser),
            laser_max_age_ms=settings.laser_max_age_ms,
        )

    return factory


async def drive_until_it_holds(client: Client, hold_s: float) -> list[str]:
    """Forward steps until they have been refused for ``hold_s`` (new scans came and still
    refuse): the motion header of each."""
    motions: list[str] = []
    refused_since: float | None = None
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        response = await client.get("/laser.fow.txt")
        assert response.status in (200, 503), await response.text()
        if response.status == 503:  # no scan yet: the driver is still starting
            await asyncio.sleep(0.1)
            continue
        motions.append(response.headers["X-Morduc-Motion"])
        if motions[-1].startswith("refused"):
            refused_since = refused_since or time.monotonic()
            if time.monotonic() - refused_since > hold_s:
                return motions
            await asyncio.sleep(0.05)
        else:
            refused_since = None
    raise AssertionError(f"forward steps never held: {motions}")


@pytest.mark.slow
async def test_a_delayed_scan_at_9600_baud_stops_the_robot_at_the_stop(
    aiohttp_client: Any, rig: SimRig, tmp_path: Path
) -> None:
    # attack: 390 ms on the line and 250 ms of delivery delay; the robot stopped 164 mm
    # inside a 700 mm stop. The driver stamps each scan when it was measured but the delay
    # (before the first byte) is invisible to it: --laser-latency-ms says how much to allow.
    link = tmp_path / "ttyLMS"
    faults = Faults(delay_ms=250.0)
    with LMS200Emulator(rig.robot.laser_scan, link, baud=9600, faults=faults) as emulator:
        settings = load_settings(
            move_rate=1000.0,
            safety_stop_mm=700.0,
            laser_max_age_ms=1500.0,
            laser_latency_ms=300.0,
        )
        spec = f"lms200:{link}?baud=9600&mode=continuous"
        client = await aiohttp_client(make_app(settings, robot_over(rig, spec)))
        motions = await drive_until_it_holds(client, hold_s=1.5)
        assert emulator.stats()["delayed_scans"] >= 3
    robot = rig.robot
    clearance = robot._clearance(robot.true_pose)
    assert motions.count("ok") >= 5, motions
    assert all(m == "ok" or m.startswith("refused obstacle") for m in motions), motions
    assert robot.bumpers() == 0
    assert 700.0 - NOISE_MM <= clearance <= 700.0 + STEP_MM + NOISE_MM, (clearance, motions)
