"""Taking one snapshot: the camera's frame, the laser of the same instant and the odometry.

A camera that fails is retried with back-off while the snapshots go on with the laser alone
(at about the frame rate); a laser that fails leaves image-only snapshots. Everything here
blocks: the frame loop calls it from its capture thread.
"""

from __future__ import annotations

import logging
import time

from protocol.headers import LaserData
from server.clock import ReplyClock
from server.counters import Counters
from server.errors import DeviceError
from server.laser_rig import LaserRig, PrimaryRead
from server.snapshot import Snapshot
from server.sources.base import CameraSource, DriveSource, StereoFrame

log = logging.getLogger(__name__)

CAMERA_RETRY_S = (0.1, 0.2, 0.5, 1.0)
"""Back-off between attempts to read a camera that failed."""


class Capture:
    """Takes snapshots of the robot's sources, numbered from 1."""

    def __init__(
        self,
        camera: CameraSource,
        drive: DriveSource,
        laser: LaserRig,
        counters: Counters,
        *,
        clock: ReplyClock,
        laser_max_age_ms: float = 500.0,
    ) -> None:
        self.camera = camera
        self.drive = drive
        self.laser = laser
        self.counters = counters
        self.clock = clock
        self.laser_max_age_ms = laser_max_age_ms
        self.idle_period_s = 1.0 / 30.0
        """How often laser-only snapshots are taken while the camera is down."""
        self.seq = 0
        """The number of the last snapshot taken."""
        self.laser_now = PrimaryRead()
        """The primary laser's latest read (capture or idle)."""
        self._camera_failures = 0
        self._camera_retry_at = 0.0
        self._camera_error = "no frame yet"

    def take(self) -> Snapshot:
        """One snapshot: frame, laser and odometry of one instant."""
        started = time.monotonic()
        frame = self._read_camera(started)
        camera_error: str | None = None
        if frame is None:
            camera_error = self._camera_error
            time.sleep(self.idle_period_s)  # laser-only snapshots at about the frame rate
        laser, age, laser_error = self.read_primary()
        rig = self.laser.compose(
            PrimaryRead(laser, self.laser_now.stamp, laser_error), age, frame, self.counters
        )
        self.seq += 1
        return Snapshot(
            seq=self.seq,
            taken=frame.stamp if frame is not None else started,
            tick_count_ms=self.clock.tick_count_ms(),
            frame=frame,
            laser=rig.laser,
            laser_age_ms=rig.age_ms,
            laser_stale=rig.age_ms is None or rig.age_ms > self.laser_max_age_ms,
            stereo_scan=rig.stereo_scan,
            stereo_laser=rig.stereo_laser,
            drive=self.drive.state(),
            camera_error=camera_error,
            laser_error=rig.error,
            range_scans=rig.range_scans,
        )

    def read_primary(self) -> tuple[LaserData | None, float | None, str | None]:
        """The primary laser's scan, its age (ms) and error now."""
        read = self.laser.read_primary(self.counters)
        if read is None:
            return None, None, None
        self.laser_now = read
        if read.laser is None or read.stamp is None:
            return None, None, read.error
        return read.laser, self.clock.laser_age_ms(read.stamp), None

    def _read_camera(self, now: float) -> StereoFrame | None:
        """The camera's next frame, ``None`` while it fails (retried with back-off)."""
        if now < self._camera_retry_at:
            return None
        try:
            frame = self.camera.read()
        except Exception as err:  # any backend failure: retry with back-off
            self._camera_error = f"camera {self.camera.name}: {err}"
            self.counters.count("camera_errors")
            delay = CAMERA_RETRY_S[min(self._camera_failures, len(CAMERA_RETRY_S) - 1)]
            self._camera_retry_at = time.monotonic() + delay
            self._camera_failures += 1
            if self._camera_failures in (1, 10) or self._camera_failures % 100 == 0:
                log.warning(
                    "%s failed (%d in a row)",
                    self._camera_error,
                    self._camera_failures,
                    exc_info=not isinstance(err, DeviceError | OSError),
                )
            return None
        self._camera_failures = 0
        return frame
