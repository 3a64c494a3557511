"""Whether a step is safe to make: the safety stop.

A forward step is refused when the laser's nearest return in the robot's path (its width
plus a margin, ahead) is nearer than ``safety_stop_mm``, when a front bumper is pressed, or
when the laser is stale or missing. Backward steps and turns are always allowed: they are
how the driver gets out. Who may move at all is :mod:`server.access`'s business.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol.headers import BEARING_AHEAD, BEARING_LEFT
from protocol.resources import Move
from server.config import ServerSettings
from server.robot import Snapshot
from server.sources.base import DriveState

FRONT_BUMPERS = (14, 15, 0, 1, 2)
"""Bumpers within 45 degrees of straight ahead (bit 0 ahead, counter-clockwise)."""


@dataclass(frozen=True, slots=True)
class MotionVerdict:
    """Whether a move was made, and why not; the ``X-Morduc-Motion`` header's value."""

    allowed: bool
    reason: str = ""
    distance_mm: float | None = None

    def header(self) -> str:
        """``ok``, ``refused obstacle 240``, ``refused bumper``, ``refused laser stale``."""
        if self.allowed:
            return "ok"
        if self.distance_mm is not None:
            return f"refused {self.reason} {round(self.distance_mm)}"
        return f"refused {self.reason}"


def laser_points(
    ranges_mm: npt.NDArray[np.float64],
    taken: DriveState | None = None,
    now: DriveState | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The returns as (ahead, left) mm in the robot's frame, moved from ``taken`` to ``now``.

    A scan taken at the odometry pose ``taken`` is carried by the odometry into the frame of
    the pose ``now``, so a move can be checked against the scan before a newer one exists.

    Parameters
    ----------
    ranges_mm : (181,) float array, NaN where there is no return; index = bearing degrees.

    Returns
    -------
    ahead, left : (181,) float arrays (NaN where there is no return).
    """
    ahead = ranges_mm * BEARING_AHEAD
    left = ranges_mm * BEARING_LEFT
    if taken is None or now is None:
        return ahead, left
    t0, t1 = math.radians(taken.theta_deg), math.radians(now.theta_deg)
    world_x = taken.x_mm + ahead * math.cos(t0) - left * math.sin(t0)
    world_y = taken.y_mm + ahead * math.sin(t0) + left * math.cos(t0)
    dx, dy = world_x - now.x_mm, world_y - now.y_mm
    return dx * math.cos(t1) + dy * math.sin(t1), -dx * math.sin(t1) + dy * math.cos(t1)


def nearest_in_path(
    ahead: npt.NDArray[np.float64], left: npt.NDArray[np.float64], half_width_mm: float
) -> float | None:
    """Nearest distance ahead of the returns inside a corridor ``half_width_mm`` each side."""
    with np.errstate(invalid="ignore"):
        inside = (np.abs(left) <= half_width_mm) & (ahead > 0)
    if not np.any(inside):
        return None
    return float(np.min(ahead[inside]))


class MotionGate:
    """The safety stop: whether a step may be made from what the robot senses."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings

    def safe(self, move: Move, snapshot: Snapshot, now: DriveState | None = None) -> MotionVerdict:
        """Whether ``move`` may be made: the laser of ``snapshot``, the drive state ``now``.

        ``now`` (default: the snapshot's own) is where the robot is, moves after the
        snapshot included: its bumpers count, and the scan is carried there by odometry.
        """
        if move is not Move.FORWARD:
            return MotionVerdict(True)
        state = now or snapshot.drive
        if any(state.collisions >> bit & 1 for bit in FRONT_BUMPERS):
            return MotionVerdict(False, "bumper")
        if snapshot.laser is None:
            return MotionVerdict(False, "laser missing")
        if snapshot.laser_stale:
            return MotionVerdict(False, "laser stale")
        half = self.settings.robot_width_mm / 2.0 + self.settings.path_margin_mm
        ahead, left = laser_points(snapshot.laser.ranges_mm(), snapshot.drive, state)
        nearest = nearest_in_path(ahead, left, half)
        if nearest is not None and nearest < self.settings.safety_stop_mm:
            return MotionVerdict(False, "obstacle", nearest)
        return MotionVerdict(True)
