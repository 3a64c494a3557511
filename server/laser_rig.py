"""The laser of the replies, composed from its sensors: a measuring laser (the LMS200 or
the simulator's), the stereo-derived scan in its place, both side by side, or both fused.

:class:`LaserRig` owns those sources: it reads the measuring one, feeds the stereo scan a
camera frame, combines the two as its mode says and closes them. The robot keeps only the
timing (ages, snapshots); what the safety stop reads is each sensor's :class:`RangeScan`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from protocol.headers import LaserData
from protocol.laserscan import LaserScan
from server.counters import Counters
from server.errors import DeviceError
from server.safety import RangeScan
from server.sources.base import LaserReading, LaserSource, StereoFrame, close_each

log = logging.getLogger(__name__)

LaserMode = Literal["primary", "stereo", "both", "fused"]
RANGE_SENSORS: dict[LaserMode, tuple[str, ...]] = {
    "primary": ("primary",),
    "stereo": ("stereo",),
    "both": ("primary", "stereo"),
    "fused": ("primary", "stereo"),
}
"""Which range sensors each laser mode has: the safety stop reads every one."""


class StereoRanging(Protocol):
    """What the rig needs of the stereo-derived scan (:class:`server.stereo.source.StereoLaser`):
    fed each camera frame, it gives the scan as a ``LaserScan``, in the Morduc form and as the
    safety stop reads it."""

    @property
    def min_range_mm(self) -> float:
        """Nearer than this nothing can be measured (mm from the camera)."""

    def update(self, frame: StereoFrame) -> LaserReading:
        """Scan one frame (blocking); it becomes the latest scan."""

    def latest_scan(self) -> LaserScan | None:
        """The latest scan's REP 117 ranges, ``None`` before the first frame."""

    def range_scan(self) -> RangeScan | None:
        """The latest scan on the laser's 181 bearings for the safety stop."""

    def close(self) -> None:
        """Forget the latest scan; harmless twice."""


@dataclass(frozen=True, slots=True)
class PrimaryRead:
    """The measuring laser's latest read: its scan and stamp (``time.monotonic()``), or
    the error saying why there is none."""

    laser: LaserData | None = None
    stamp: float | None = None
    error: str | None = None


@dataclass(frozen=True, slots=True)
class RigReading:
    """The laser part of one snapshot."""

    laser: LaserData | None
    """The replies' laser (``Data``)."""
    age_ms: float | None
    error: str | None
    stereo_scan: LaserScan | None
    stereo_laser: LaserData | None
    """The stereo scan beside the primary (``X-Stereo-Laser``, mode ``both``)."""
    range_scans: tuple[RangeScan, ...]


@dataclass(frozen=True, slots=True)
class LaserRig:
    """How the laser of the replies is made: a primary source, the stereo scan, or both.

    ``mode`` is ``primary`` (the LMS200 or the simulator's), ``stereo`` (the stereo scan in
    its place), ``both`` (primary in ``Data``, stereo in ``X-Stereo-Laser``) or ``fused``
    (per bearing the nearer valid of the two).
    """

    mode: LaserMode
    primary: LaserSource | None
    stereo: StereoRanging | None = None
    """The stereo scan where the mode needs one."""
    fuse: Callable[[LaserData, LaserData], LaserData] | None = None

    @property
    def sensors(self) -> tuple[str, ...]:
        """The range sensors of this mode (see :data:`RANGE_SENSORS`)."""
        return RANGE_SENSORS[self.mode]

    def read_primary(self, counters: Counters) -> PrimaryRead | None:
        """The primary laser's scan now (blocking); ``None`` where the mode has none."""
        source = self.primary
        if source is None:
            return None
        counters.count("laser_reads")
        try:
            reading = source.read()
        except Exception as err:  # any backend failure: this snapshot has no laser
            counters.count("laser_errors")
            if not isinstance(err, DeviceError | OSError):
                log.exception("laser %s failed", source.name)
            return PrimaryRead(error=f"laser {source.name} failed: {err}")
        if reading is None:
            return PrimaryRead(error=f"no laser scan yet from {source.name}")
        return PrimaryRead(reading.laser, reading.stamp)

    def compose(
        self,
        primary: PrimaryRead,
        age_ms: float | None,
        frame: StereoFrame | None,
        counters: Counters,
    ) -> RigReading:
        """The snapshot's laser from the primary's read (``age_ms`` old) and ``frame``
        (the stereo scan is made from it here, blocking)."""
        laser, age, error = primary.laser, age_ms, primary.error
        ranging: dict[str, RangeScan] = {}
        if laser is not None and primary.stamp is not None and self.primary is not None:
            ranging["primary"] = RangeScan.from_laser_data(laser, primary.stamp, self.primary.name)
        scan: LaserScan | None = None
        stereo: LaserData | None = None
        if self.stereo is not None and frame is not None:
            try:
                stereo_reading = self.stereo.update(frame)
                scan = self.stereo.latest_scan()
                stereo = stereo_reading.laser
                stereo_range = self.stereo.range_scan()
                if stereo_range is not None:
                    ranging["stereo"] = stereo_range
                counters.count("stereo_scans")
            except (DeviceError, ValueError) as err:
                counters.count("stereo_errors")
                error = f"stereo scan failed: {err}"
        if self.mode == "stereo":
            laser, age = stereo, 0.0 if stereo is not None else None
        elif self.mode == "fused" and self.fuse is not None:
            if laser is not None and stereo is not None:
                laser = self.fuse(laser, stereo)
            elif laser is None:
                laser = stereo
        return RigReading(
            laser=laser,
            age_ms=age,
            error=error,
            stereo_scan=scan,
            stereo_laser=stereo if self.mode == "both" else None,
            range_scans=tuple(ranging[k] for k in self.sensors if k in ranging),
        )

    def close(self) -> None:
        """Close the primary laser and the stereo scan (each once, both even if one fails)."""
        close_each((self.primary, self.stereo))
