"""Where the robot was when: the odometry pose after each step, with when the step ended.

The safety stop carries each scan from the pose at which it was measured (looked up here by
the scan's stamp) to where the robot is. Written on the event loop under the move lock, read
from the capture thread too: every access takes the history's lock.
"""

from __future__ import annotations

import bisect
import math
import threading

from server.sources.base import DriveState

POSE_HISTORY = 256
"""Steps remembered, so that a scan is carried from the pose at which it was measured."""


class PoseHistory:
    """(when a step ended, the drive's state after it), oldest first, the last
    :data:`POSE_HISTORY` of them; before the first step, the pose the robot stood at."""

    def __init__(self, size: int = POSE_HISTORY) -> None:
        self.size = size
        self._lock = threading.Lock()
        self._ends: list[float] = []
        self._poses: list[DriveState] = []

    def __bool__(self) -> bool:
        with self._lock:
            return bool(self._poses)

    def begin(self, pose: DriveState) -> None:
        """The pose the robot stood at before any step (kept only when nothing is yet)."""
        with self._lock:
            if not self._poses:
                self._ends.append(-math.inf)
                self._poses.append(pose)

    def add(self, ended: float, pose: DriveState) -> None:
        """A step ended at ``time.monotonic()`` ``ended`` with the robot at ``pose``."""
        with self._lock:
            self._ends.append(ended)
            self._poses.append(pose)
            del self._ends[: -self.size], self._poses[: -self.size]

    def at(self, stamp: float) -> DriveState | None:
        """The pose at ``time.monotonic()`` ``stamp``: after the last step that had ended by
        then (a scan measured during a step is carried from before it, so the step's travel
        counts against it); the oldest remembered pose before the history; ``None`` when
        nothing is remembered yet."""
        poses = self.between(stamp, stamp)
        return poses[0] if poses else None

    def between(self, start: float, end: float) -> list[DriveState]:
        """Every pose the robot had from ``start`` to ``end`` (monotonic times), the pose at
        ``start`` first (see :meth:`at`); empty when nothing is remembered yet."""
        with self._lock:
            if not self._poses:
                return []
            first = bisect.bisect_right(self._ends, start)
            last = bisect.bisect_right(self._ends, end)
            return [self._poses[max(0, first - 1)], *self._poses[first:last]]
