"""The ``/status.json`` document: the robot's health, its sources, counters and settings.

:func:`robot_status` is the robot's part (frame rate, the laser's age, the sources and
their counters, the odometry); :func:`status_document` puts it together with the server's
own (uptime, HTTP counters, streams, connections, the settings in force, the camera model).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

from protocol.camera import StereoHeadModel
from protocol.headers import LaserData
from server.config import ServerSettings

if TYPE_CHECKING:
    from server.robot import Robot
    from server.snapshot import Snapshot

Document = dict[str, object]


def robot_status(robot: Robot) -> Document:
    """The robot's part of ``/status.json``."""
    snap = robot.latest
    laser_source = robot.laser.primary
    return {
        "tick_count_ms": robot.tick_count_ms(),
        "frame_rate_hz": round(robot.frame_rate(), 2),
        "capturing": robot.capturing,
        "sources": {
            "camera": robot.camera.name,
            "laser": laser_source.name if laser_source is not None else None,
            "laser_mode": robot.laser.mode,
            "drive": robot.drive.name,
        },
        "camera_error": snap.camera_error if snap else None,
        "camera": {"device": robot.camera.stats()},
        "laser": {
            **laser_status(robot, snap),
            "device": dict(laser_source.stats()) if laser_source is not None else {},
        },
        "odometry": snap.odometry().to_dict() if snap else None,
        "counters": robot.counter_values(),
    }


def laser_status(robot: Robot, snap: Snapshot | None) -> Document:
    """The laser of the replies now: the primary's latest read (read while idle too) where
    it is the replies' laser, else the latest snapshot's, aged to now."""
    now = time.monotonic()
    laser: LaserData | None
    age: float | None
    if robot.laser.mode in ("primary", "both") and robot.laser.primary is not None:
        now_read = robot.laser_now
        laser, stamp, error = now_read.laser, now_read.stamp, now_read.error
        age = None if stamp is None else max(0.0, (now - stamp) * 1000.0)
    elif snap is not None:
        laser, error = snap.laser, snap.laser_error
        age = (
            None
            if snap.laser_age_ms is None
            else (snap.laser_age_ms + max(0.0, now - snap.taken) * 1000.0)
        )
    else:
        laser, age, error = None, None, None
    stereo = robot.laser.stereo
    return {
        "age_ms": None if age is None else round(age, 1),
        "stale": age is None or age > robot.laser_max_age_ms,
        "error": error,
        "min_mm": laser.min_mm if laser is not None else None,
        "stereo_min_range_mm": None if stereo is None else round(stereo.min_range_mm),
    }


def status_document(
    robot: Robot,
    settings: ServerSettings,
    *,
    uptime_s: float,
    http: Mapping[str, int],
    streams: int,
    connections: Mapping[str, object] | None,
    camera_model: StereoHeadModel | None,
) -> Document:
    """The whole ``/status.json`` document."""
    return {
        "uptime_s": round(uptime_s, 1),
        "robot": robot_status(robot),
        "http": dict(http),
        "streams": streams,
        "connections": dict(connections) if connections is not None else None,
        "settings": settings.model_dump(mode="json", exclude={"move_token"}),
        "camera_model": camera_model.model_dump(mode="json") if camera_model else None,
    }


def to_json(document: Document) -> str:
    """The document as strict JSON: a non-finite number becomes ``null``, anything else
    that JSON has no form for its ``str``."""
    return json.dumps(_finite(document), allow_nan=False, default=str)


def _finite(value: object) -> object:
    """``value`` with every non-finite float inside it replaced by ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(item) for item in value]
    return value
