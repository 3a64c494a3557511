"""One instant of the robot: everything a reply built from it can need.

A :class:`Snapshot` is taken per camera frame (:mod:`server.capture`) and shared by every
request and stream viewer until the next: the frame, the laser of the same instant, the
odometry, and the replies built from it. Its views' JPEGs are the encoder's
(:mod:`server.encoder`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from protocol.headers import NO_RETURN, LaserData, Odometry
from protocol.laserscan import LaserScan
from server.safety import RangeScan
from server.sources.base import DriveState, StereoFrame


class RobotStoppedError(Exception):
    """The robot is shutting down: no more snapshots."""


class UnavailableError(Exception):
    """A part a reply needs is not available now (the server answers 503)."""


@dataclass(eq=False)
class Snapshot:
    """Everything one reply can need from one instant."""

    seq: int
    taken: float
    """``time.monotonic()`` when the frame was taken (its source's stamp), else when the
    laser-only capture began: a move waits for a snapshot taken after its step."""
    tick_count_ms: int
    frame: StereoFrame | None
    laser: LaserData | None
    laser_age_ms: float | None
    laser_stale: bool
    stereo_scan: LaserScan | None
    stereo_laser: LaserData | None
    drive: DriveState
    camera_error: str | None = None
    laser_error: str | None = None
    range_scans: tuple[RangeScan, ...] = ()
    """What the safety stop reads: each range sensor's latest scan, stamped with the time
    it was measured."""
    replies: dict[str, tuple[bytes, Mapping[str, str]]] = field(default_factory=dict, repr=False)
    """Body and headers per resource name (and ``scan.json`` source), built once per
    snapshot by the handlers."""
    _odometry: Odometry | None = field(default=None, repr=False)

    def odometry(self) -> Odometry:
        """The ``Server`` header's odometry at this instant (built once)."""
        if self._odometry is not None:
            return self._odometry
        low = self.laser.min_mm if self.laser is not None else None
        self._odometry = Odometry(
            tick_count_ms=self.tick_count_ms,
            x_mm=self.drive.x_mm,
            y_mm=self.drive.y_mm,
            theta_deg=self.drive.theta_deg,
            collisions=self.drive.collisions,
            min_laser_mm=low if low is not None else NO_RETURN,
        )
        return self._odometry
