"""``emulate --follow``: scans cast from the pose a Morduc server reports."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np
import pytest

from server.lms200.follow import FollowedRobot, odometry_of, world_pose
from server.sim.robot import SimRobot
from server.sim.scene import Pose

pytestmark = pytest.mark.timeout(60)


class _StatusServer:
    """A stand-in for morduc-server's ``/status.json``, with a pose the test sets."""

    def __init__(self) -> None:
        self.odometry: dict[str, Any] | None = {"x_mm": 0.0, "y_mm": 0.0, "theta_deg": 0.0}
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                body = json.dumps({"robot": {"odometry": owner.odometry}}).encode()
                self.send_response(200 if self.path == "/status.json" else 404)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
                return

        self.http = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.http.server_address[1]}"
        self._thread = threading.Thread(target=self.http.serve_forever, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.http.shutdown()
        self.http.server_close()
        self._thread.join()


@pytest.fixture
def status_server() -> Iterator[_StatusServer]:
    server = _StatusServer()
    yield server
    server.close()


def test_world_pose_composes_the_odometry_onto_the_start() -> None:
    start = Pose(x_mm=-1000.0, y_mm=-3000.0, theta_deg=90.0)
    pose = world_pose(start, 500.0, 100.0, 30.0)
    assert pose.x_mm == pytest.approx(-1100.0)
    assert pose.y_mm == pytest.approx(-2500.0)
    assert pose.theta_deg == pytest.approx(120.0)


@pytest.mark.parametrize(
    ("status", "message"),
    [
        ({"robot": {"odometry": None}}, "no robot.odometry pose yet"),
        ({}, "no robot.odometry pose yet"),
        ({"robot": {"odometry": {"x_mm": "a", "y_mm": 0, "theta_deg": 0}}}, "not three finite"),
    ],
)
def test_a_status_without_a_pose_is_refused(status: Any, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        odometry_of(status)


def test_scans_follow_the_pose_the_server_reports(status_server: _StatusServer) -> None:
    with FollowedRobot("lab", status_server.url, poll_s=0.01) as followed:
        deadline = time.monotonic() + 5
        while followed.updates == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert followed.pose == followed.start
        status_server.odometry = {"x_mm": 1500.0, "y_mm": 0.0, "theta_deg": 45.0}
        target = world_pose(followed.start, 1500.0, 0.0, 45.0)
        while followed.pose != target and time.monotonic() < deadline:
            time.sleep(0.01)
        assert followed.pose == target
        scan = followed().ranges_mm()
    truth = SimRobot.from_scene("lab").scanner.true_ranges_mm(target)
    hit = np.isfinite(scan) & np.isfinite(truth)
    assert hit.sum() > 90
    assert np.abs(scan[hit] - truth[hit]).max() < 100


def test_an_unreachable_server_keeps_the_last_pose(caplog: pytest.LogCaptureFixture) -> None:
    with FollowedRobot("lab", "http://127.0.0.1:9", poll_s=0.01) as followed:
        time.sleep(0.3)
        assert followed.updates == 0
        assert followed.pose == followed.start
        assert len(followed().samples) == 181
    warnings = [r for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "unavailable" in warnings[0].getMessage()


def test_follow_needs_an_http_url() -> None:
    with pytest.raises(ValueError, match="needs the server's http:// URL"):
        FollowedRobot("lab", "127.0.0.1:8080")
