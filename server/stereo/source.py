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

from protocol.headers import AHEAD_BEARING, LASER_SAMPLES, NO_RETURN, LaserData
from protocol.laserscan import READ_ERROR, LaserScan, to_laser_data
from server.safety import RangeScan
from server.sources.base import CameraModel, LaserReading, LaserSource, StereoFrame
from server.stereo.scan import ScanConfig, StereoScanner

logger = logging.getLogger(__name__)


class StereoLaser(LaserSource):
    """A planar "laser" made from the stereo camera's frames (seed 000).

    Nothing is captured here: the robot's frame loop calls :meth:`update` with each frame
    (from a worker thread; a scan takes about a millisecond), and :meth:`read` returns the
    latest result in the Morduc form, :meth:`latest_scan` as a :class:`LaserScan`.

    The :class:`LaserScan` is in the left eye's frame. ``offset_mm`` is where that eye sits in
    the robot's laser frame (x ahead, y to the left, mm; the simulator's head: 100 mm ahead,
    half the baseline to the left): the Morduc form is then re-projected into the laser's
    frame (:func:`reframe`), so ``stereo`` and ``fused`` modes measure from the same point as
    the LMS200. ``(0, 0)`` resamples by nearest ray (:func:`protocol.laserscan.to_laser_data`).
    """

    name = "stereo"

    def __init__(self, scanner: StereoScanner, offset_mm: tuple[float, float] = (0.0, 0.0)) -> None:
        self.scanner = scanner
        self.offset_mm = (float(offset_mm[0]), float(offset_mm[1]))
        self._lock = threading.Lock()
        self._reading: LaserReading | None = None
        self._scan: LaserScan | None = None
        self._range_scan: RangeScan | None = None
        self._closed = False

    @classmethod
    def from_camera_model(
        cls,
        model: CameraModel,
        config: ScanConfig | None = None,
        offset_mm: tuple[float, float] = (0.0, 0.0),
    ) -> StereoLaser:
        """For an already rectified head such as the simulator's."""
        return cls(StereoScanner.from_camera_model(model, config), offset_mm)

    @classmethod
    def from_calibration_file(
        cls,
        path: str | Path,
        config: ScanConfig | None = None,
        offset_mm: tuple[float, float] = (0.0, 0.0),
    ) -> StereoLaser:
        """For a real head calibrated by ``morduc-stereo calibrate``."""
        return cls(StereoScanner.from_calibration_file(path, config), offset_mm)

    def update(self, frame: StereoFrame) -> LaserReading:
        """Scan one side-by-side frame; it becomes the latest reading (stamped as the frame).

        Raises :class:`server.stereo.scan.StereoScanError` for a frame of the wrong size.
        """
        with self._lock:
            previous = self._reading
        scan_time = max(0.0, frame.stamp - previous.stamp) if previous is not None else 0.0
        scan = self.scanner.scan(frame, scan_time=scan_time)
        laser = (
            to_laser_data(scan) if self.offset_mm == (0.0, 0.0) else reframe(scan, self.offset_mm)
        )
        reading = LaserReading(laser=laser, stamp=frame.stamp)
        ranging = range_scan(scan, self.offset_mm, frame.stamp)
        with self._lock:
            self._scan, self._reading, self._range_scan = scan, reading, ranging
        return reading

    def read(self) -> LaserReading | None:
        """The latest scan in the Morduc form, ``None`` before the first frame."""
        with self._lock:
            return self._reading

    @property
    def min_range_mm(self) -> float:
        """Nearer than this (from the left eye) nothing can be measured: ``f * B / d_max``."""
        return self.scanner.range_min * 1000.0

    def range_scan(self) -> RangeScan | None:
        """The latest scan as the safety stop reads it (:func:`range_scan`)."""
        with self._lock:
            return self._range_scan

    def latest_scan(self) -> LaserScan | None:
        """The latest scan as ``sensor_msgs/LaserScan`` fields, ``None`` before the first."""
        with self._lock:
            return self._scan

    def close(self) -> None:
        """Forget the latest scan; harmless twice."""
        with self._lock:
            self._reading = self._scan = self._range_scan = None
        if not self._closed:
            self._closed = True
            logger.debug("stereo laser closed")


def fuse_nearest(a: LaserData, b: LaserData) -> LaserData:
    """Per bearing, the nearer valid return of two scans in the Morduc form.

    Where only one is valid it is taken; where neither is, ``a``'s no-return code is kept
    (``a`` is the primary sensor, e.g. the LMS200). Both inputs are left as they are.
    """
    raw_a, raw_b = a.array(copy=False), b.array(copy=False)
    valid_a, valid_b = a.valid(), b.valid()
    take_b = valid_b & (~valid_a | (raw_b < raw_a))
    return LaserData.from_array(np.where(take_b, raw_b, raw_a))


def reframe(scan: LaserScan, offset_mm: tuple[float, float]) -> LaserData:
    """A scan taken at ``offset_mm`` (x ahead, y left of the laser) in the laser's Morduc form.

    Each finite ray becomes a point, moved by the offset, binned to its nearest one-degree
    bearing; a bearing keeps its nearest point. Bearings without a point take the code of
    the rays pointing their way: 8191 for ``+inf`` or no ray at all, 8186 for ``NaN``
    (``-inf`` rays give ``range_min`` along their own direction, as a point).

    Parameters
    ----------
    scan : LaserScan
        In the sensor's own frame (angle 0 ahead, counter-clockwise positive).
    offset_mm : tuple of float
        The sensor's position in the laser's frame, mm.
    """
    angles = scan.angles()
    ranges_mm = scan.array() * 1000.0
    ranges_mm[np.isneginf(ranges_mm)] = scan.range_min * 1000.0
    finite = np.isfinite(ranges_mm)
    x = ranges_mm[finite] * np.cos(angles[finite]) + offset_mm[0]
    y = ranges_mm[finite] * np.sin(angles[finite]) + offset_mm[1]
    out = np.full(LASER_SAMPLES, np.inf)
    index = np.rint(np.degrees(np.arctan2(y, x))).astype(np.int64) + AHEAD_BEARING
    inside = (index >= 0) & (index < LASER_SAMPLES)
    np.minimum.at(out, index[inside], np.hypot(x, y)[inside])
    direction = np.rint(np.degrees(angles[~finite])).astype(np.int64) + AHEAD_BEARING
    codes = np.where(np.isnan(ranges_mm[~finite]), READ_ERROR, NO_RETURN)
    seen = (direction >= 0) & (direction < LASER_SAMPLES)
    fallback = np.full(LASER_SAMPLES, NO_RETURN)
    fallback[direction[seen]] = codes[seen]
    return LaserData.from_ranges_mm(out, no_return=fallback)


def range_scan(scan: LaserScan, offset_mm: tuple[float, float], stamp: float) -> RangeScan:
    """The scan on the laser frame's 181 bearings for the safety stop, REP 117 kept.

    Like :func:`reframe`, each finite ray becomes a point moved by the offset and a bearing
    keeps its nearest point; a ``-inf`` ray ("too near to measure") marks the bearing of its
    ``range_min`` point as too near within that point's distance, whatever else is there; a
    bearing with only ``NaN`` and ``+inf`` rays is unknown if any is ``NaN``, else free;
    bearings no ray points at are outside the camera's view (not seen).
    """
    angles = scan.angles()
    ranges_mm = scan.array() * 1000.0
    near = np.isneginf(ranges_mm)
    reach = np.where(near, scan.range_min * 1000.0, ranges_mm)
    point = np.isfinite(reach)
    x = reach[point] * np.cos(angles[point]) + offset_mm[0]
    y = reach[point] * np.sin(angles[point]) + offset_mm[1]
    index = np.rint(np.degrees(np.arctan2(y, x))).astype(np.int64) + AHEAD_BEARING
    inside = (index >= 0) & (index < LASER_SAMPLES)
    distance = np.hypot(x, y)
    out = np.full(LASER_SAMPLES, np.inf)
    seen = np.zeros(LASER_SAMPLES, bool)
    is_near = near[point]
    returns = inside & ~is_near
    np.minimum.at(out, index[returns], distance[returns])
    seen[index[inside]] = True
    direction = np.rint(np.degrees(angles[~point])).astype(np.int64) + AHEAD_BEARING
    looked = (direction >= 0) & (direction < LASER_SAMPLES)
    seen[direction[looked]] = True
    invalid = np.zeros(LASER_SAMPLES, bool)
    invalid[direction[looked & np.isnan(ranges_mm[~point])]] = True
    out[invalid & np.isinf(out)] = np.nan
    near_mm = np.zeros(LASER_SAMPLES)
    too_near = inside & is_near
    np.maximum.at(near_mm, index[too_near], distance[too_near])
    out[near_mm > 0] = -np.inf
    return RangeScan("stereo", out, stamp, near_mm=near_mm, seen=seen)
