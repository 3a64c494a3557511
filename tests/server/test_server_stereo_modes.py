"""``--laser stereo|both|fused``: the stereo-derived scan in place of or beside the LMS200."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient

from protocol.headers import LASER_SAMPLES, LaserData, parse_data_header
from server import wiring
from server.config import load_settings
from server.sources import registry
from server.sources.base import LaserReading, LaserSource

from .conftest import MakeClient

Client = TestClient[Any, web.Application]


async def laser_of(client: Client, path: str, header: str = "Data") -> LaserData:
    response = await client.get(path)
    assert response.status == 200, await response.text()
    return parse_data_header(response.headers[header])


def agreement_mm(a: LaserData, b: LaserData) -> tuple[int, float]:
    both = a.valid() & b.valid()
    diff = np.abs(a.array()[both] - b.array()[both])
    return int(both.sum()), float(np.median(diff)) if diff.size else float("nan")


async def test_both_serves_the_stereo_scan_beside_the_lms200(make_client: MakeClient) -> None:
    client = await make_client(scene="desk_2m_a", laser="both")
    response = await client.get("/datilaserandimg.jpg")
    lms200 = parse_data_header(response.headers["Data"])
    stereo = parse_data_header(response.headers["X-Stereo-Laser"])
    count, median = agreement_mm(lms200, stereo)
    assert count >= 20, "the desk's objects stand in both sensors' view"
    assert median < 60.0, f"stereo and LMS200 disagree by {median} mm"
    assert stereo.samples[0] == 8191 and stereo.samples[180] == 8191, "outside the view"
    text = await client.get("/stereolaser.txt")
    assert text.status == 200
    assert len(parse_data_header(await text.text()).samples) == LASER_SAMPLES
    scan = json.loads(await (await client.get("/scan.json?source=stereo")).text())
    assert abs(scan["angle_min"] - -0.83776) < 0.02 or scan["angle_min"] > -0.84
    assert scan["angle_increment"] == 0.00873


async def test_stereo_replaces_the_laser(make_client: MakeClient) -> None:
    client = await make_client(scene="lab", laser="stereo")
    laser = await laser_of(client, "/laser.txt")
    # the camera sees ~80 degrees, less the matcher's margin; the walls all have texture
    assert 50 <= LASER_SAMPLES - laser.no_return_count <= 90
    status = json.loads(await (await client.get("/status.json")).text())
    assert status["robot"]["sources"]["laser_mode"] == "stereo"
    assert status["robot"]["counters"]["stereo_scans"] >= 1


async def test_fused_is_the_nearer_valid_of_the_two(make_client: MakeClient) -> None:
    client = await make_client(scene="lab", laser="fused")
    fused = await laser_of(client, "/laser.txt")
    sim = await make_client(scene="lab", laser="sim")
    lms200 = await laser_of(sim, "/laser.txt")
    # fused is never farther than the LMS200 where the LMS200 sees something (+noise)
    both = fused.valid() & lms200.valid()
    assert both.sum() == LASER_SAMPLES
    assert np.all(fused.array()[both] <= lms200.array()[both] + 60)
    assert fused.no_return_count <= lms200.no_return_count


def test_a_stereo_scan_that_cannot_open_closes_the_primary_laser_opened_before_it(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    class DeviceLaser(LaserSource):
        name = "device"
        closed = False

        def read(self) -> LaserReading | None:
            return None

        def close(self) -> None:
            self.closed = True

    opened: list[DeviceLaser] = []

    def open_primary(spec: str, settings: Any, holder: Any) -> LaserSource:
        opened.append(DeviceLaser())
        return opened[-1]

    monkeypatch.setattr(registry, "open_primary_laser", open_primary)
    broken = tmp_path / "broken.json"
    broken.write_text("{}")  # a file (start-up checks that), but no calibration in it
    settings = load_settings(laser="both:lms200:/dev/null", calib=str(broken))
    with pytest.raises(ValueError, match=r"calibration file .*broken\.json lacks image_width"):
        wiring.open_sources(settings)
    assert len(opened) == 1 and opened[0].closed
