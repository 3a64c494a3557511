"""``/scan.json`` in REP 117 and each source's own frame, and ``/drive.json``."""

from __future__ import annotations

import asyncio
import json
import math
import time
from pathlib import Path

import pytest

from protocol.drive import parse_drive_model
from protocol.headers import LaserData
from protocol.laserscan import LaserScan, from_json
from server.lms200.emulator import LMS200Emulator
from server.lms200.scanner import DAZZLE, Faults, room_scan
from server.sim.robot import RobotSpec

from .conftest import MakeClient


async def test_the_stereo_scan_is_in_the_left_eye_s_frame_and_its_own_window(
    make_client: MakeClient,
) -> None:
    client = await make_client(scene="lab", laser="both")
    stereo = json.loads(await (await client.get("/scan.json?source=stereo")).text())
    laser = json.loads(await (await client.get("/scan.json?source=laser")).text())
    assert stereo["header"]["frame_id"] == "camera_left"
    assert laser["header"]["frame_id"] == "laser"
    scan = LaserScan.from_dict(stereo)
    # the camera's ~80 degrees, not the laser's 180: rays outside the view are not in it
    assert -1.0 < scan.angle_min < -0.5 and 0.3 < scan.angle_max < 0.9
    assert len(scan.ranges) < 181
    assert LaserScan.from_dict(laser).angle_min == pytest.approx(-math.pi / 2)


async def test_the_laser_s_unknown_codes_are_nan_and_only_no_echo_is_free(
    make_client: MakeClient, tmp_path: Path
) -> None:
    samples = list(room_scan().samples)
    samples[10:20] = [DAZZLE] * 10
    samples[30], samples[31] = 8191, 8183
    samples[40] = 8186

    with LMS200Emulator(
        lambda: LaserData(tuple(samples)), tmp_path / "ttyLMS", faults=Faults()
    ) as lms:
        spec = f"lms200:{lms.link}?baud=9600&target_baud=38400&mode=continuous"
        client = await make_client(laser=spec, scene="empty")
        deadline = time.monotonic() + 10.0
        while (response := await client.get("/scan.json")).status != 200:
            assert time.monotonic() < deadline, await response.text()
            await asyncio.sleep(0.05)
        body = await response.text()
    document = json.loads(body, parse_constant=lambda token: pytest.fail(f"bare {token}"))
    assert document["ranges"][10:20] == ["NaN"] * 10  # dazzle: unknown
    assert document["ranges"][30:32] == ["Infinity", "Infinity"]  # nothing there
    assert document["ranges"][40] == "NaN"  # read error
    scan = from_json(body)
    assert scan.ranges[0] == pytest.approx(samples[0] / 1000.0)


async def test_drive_json_is_the_simulated_base_s_encoders(make_client: MakeClient) -> None:
    client = await make_client(scene="empty", step_mm=50.0)
    response = await client.get("/drive.json")
    assert response.status == 200 and response.content_type == "application/json"
    model = parse_drive_model(await response.read())
    spec = RobotSpec()
    assert model.wheelbase_mm == spec.wheelbase_mm
    assert model.mm_per_pulse == pytest.approx(spec.mm_per_pulse)
    assert model.slip_sigma == spec.slip_sigma
    assert model.step_mm == 50.0
    assert 'href="/drive.json"' in await (await client.get("/")).text()
