"""``emulate --follow``: the emulated scanner rides on the robot a Morduc server reports.

A thread polls the server's ``/status.json`` for the odometry pose (mm and degrees from
where the robot started) and each scan is cast from that pose in the emulator's copy of
the scene, so a server reading this emulator sees the walls its own robot drives toward.
Both must use the same scene. An unreachable server is warned about once (then once a
minute) and the last pose known is kept.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import urllib.error
import urllib.request
from typing import Any

import numpy as np

from protocol.closing import Closing
from protocol.headers import LaserData
from server.lms200.complaints import Complaints
from server.sim.robot import SimRobot
from server.sim.scene import Pose

logger = logging.getLogger(__name__)

POLL_S = 0.05
"""How often the server's pose is asked for (the scanner measures at up to 75 Hz)."""
_FETCH_TIMEOUT_S = 1.0


def world_pose(start: Pose, x_mm: float, y_mm: float, theta_deg: float) -> Pose:
    """The world pose of odometry ``(x_mm, y_mm, theta_deg)`` counted from ``start``."""
    c, s = math.cos(start.theta_rad), math.sin(start.theta_rad)
    return Pose(
        x_mm=start.x_mm + c * x_mm - s * y_mm,
        y_mm=start.y_mm + s * x_mm + c * y_mm,
        theta_deg=start.theta_deg + theta_deg,
    )


def odometry_of(status: Any) -> tuple[float, float, float]:
    """``(x_mm, y_mm, theta_deg)`` of a ``/status.json`` document; raises ``ValueError``."""
    try:
        odometry = status["robot"]["odometry"]
        values = (odometry["x_mm"], odometry["y_mm"], odometry["theta_deg"])
    except (KeyError, TypeError):
        raise ValueError("its status.json has no robot.odometry pose yet") from None
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        raise ValueError(f"its status.json pose is not three finite numbers: {values!r}")
    return float(values[0]), float(values[1]), float(values[2])


class FollowedRobot(Closing):
    """A scan provider for :class:`LMS200Emulator`: scans from the pose a server reports.

    ``url`` is the server's base URL (``http://127.0.0.1:8080``). Context-managed; ``close()``
    stops the polling thread and is idempotent.
    """

    def __init__(self, scene: str, url: str, *, seed: int = 0, poll_s: float = POLL_S) -> None:
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"--follow needs the server's http:// URL, got {url!r}")
        self.url = url.rstrip("/")
        self.robot = SimRobot.from_scene(scene, seed=seed)
        self.start = self.robot.true_pose
        self.poll_s = poll_s
        self.updates = 0
        self._pose = self.start
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._complaints = Complaints(logger, f"followed server {self.url}")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lms200-follow", daemon=True)
        self._thread.start()

    @property
    def pose(self) -> Pose:
        """The world pose scans are cast from now."""
        with self._lock:
            return self._pose

    def __call__(self) -> LaserData:
        """One noisy scan from the followed pose."""
        scanner = self.robot.scanner
        ranges = scanner.true_ranges_mm(self.pose)
        with self._lock:
            rng = np.random.default_rng(self._rng.integers(1 << 63))
        return scanner.encode(ranges, rng)

    def _run(self) -> None:
        failing = True
        while not self._stop.is_set():
            try:
                with urllib.request.urlopen(
                    f"{self.url}/status.json", timeout=_FETCH_TIMEOUT_S
                ) as response:
                    odometry = odometry_of(json.loads(response.read()))
            except (OSError, ValueError) as err:
                self._complaints.failed(str(getattr(err, "reason", err)))
                failing = True
            else:
                pose = world_pose(self.start, *odometry)
                with self._lock:
                    self._pose = pose
                    self.updates += 1
                if failing:
                    self._complaints.recovered("followed: the scans come from its robot's pose")
                    failing = False
            self._stop.wait(self.poll_s)

    def close(self) -> None:
        """Stop following; calling it twice is harmless."""
        self._stop.set()
        self._thread.join(timeout=5)
