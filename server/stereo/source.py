"""The stereo scan as a laser source, and the fusion of two scans.

:class:`StereoLaser` is fed the camera's frames by the robot's loop (``update``) and answers
``read()`` like any :class:`server.sources.base.LaserSource`; :func:`fuse_nearest` is the
``--laser fused`` rule: per bearing the nearer valid return of the two.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import numpy as np

from protocol.headers import LaserData
from protocol.laserscan import LaserScan, to_laser_data
from server.sources.base import CameraModel, LaserReading, LaserSource, StereoFrame
from server.stereo.scan import ScanConfig, StereoScanner

logger = logging.getLogger(__name__)


class StereoLaser(LaserSource):
    """A planar "laser" made from the stereo camera's frames (seed 000).

    Nothing is captured here: the robot's frame loop calls :meth:`update` with each frame
    (from a worker thread; a scan takes about a millisecond), and :meth:`read` returns the
    latest result in the Morduc form, :meth:`latest_scan` as a :class:`LaserScan`.
    """

    name = "stereo"

    def __init__(self, scanner: StereoScanner) -> None:
        self.scanner = scanner
        self._lock = threading.Lock()
        self._reading: LaserReading | None = None
        self._scan: LaserScan | None = None
        self._closed = False

    @classmethod
    def from_camera_model(cls, model: CameraModel, config: ScanConfig | None = None) -> StereoLaser:
        """For an already rectified head such as the simulator's."""
        return cls(StereoScanner.from_camera_model(model, config))

    @classmethod
    def from_calibration_file(
        cls, path: str | Path, config: ScanConfig | None = None
    ) -> StereoLaser:
        """For a real head calibrated by ``morduc-stereo calibrate``."""
        return cls(StereoScanner.from_calibration_file(path, config))

    def update(self, frame: StereoFrame) -> LaserReading:
        """Scan one side-by-side frame; it becomes the latest reading (stamped as the frame).

        Raises :class:`server.stereo.scan.StereoScanError` for a frame of the wrong size.
        """
        with self._lock:
            previous = self._reading
        scan_time = max(0.0, frame.stamp - previous.stamp) if previous is not None else 0.0
        scan = self.scanner.scan(frame, scan_time=scan_time)
        reading = LaserReading(laser=to_laser_data(scan), stamp=frame.stamp)
        with self._lock:
            self._scan, self._reading = scan, reading
        return reading

    def read(self) -> LaserReading | None:
        """The latest scan in the Morduc form, ``None`` before the first frame."""
        with self._lock:
            return self._reading

    def latest_scan(self) -> LaserScan | None:
        """The latest scan as ``sensor_msgs/LaserScan`` fields, ``None`` before the first."""
        with self._lock:
            return self._scan

    def close(self) -> None:
        """Forget the latest scan; harmless twice."""
        with self._lock:
            self._reading = self._scan = None
        if not self._closed:
            self._closed = True
            logger.debug("stereo laser closed")


def fuse_nearest(a: LaserData, b: LaserData) -> LaserData:
    """Per bearing, the nearer valid return of two scans in the Morduc form.

    Where only one is valid it is taken; where neither is, ``a``'s no-return code is kept
    (``a`` is the primary sensor, e.g. the LMS200). Both inputs are left as they are.
    """
    raw_a, raw_b = a.array(), b.array()
    valid_a, valid_b = a.valid(), b.valid()
    take_b = valid_b & (~valid_a | (raw_b < raw_a))
    fused = np.where(take_b, raw_b, raw_a)
    return LaserData(tuple(int(v) for v in fused))
