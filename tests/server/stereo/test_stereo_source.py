"""StereoLaser (the stereo scan as a laser source) and fuse_nearest."""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.headers import LASER_SAMPLES, NO_RETURN, LaserData
from protocol.laserscan import READ_ERROR, to_laser_data
from server.sources.base import CameraModel, LaserSource, StereoFrame
from server.stereo.scan import StereoScanError
from server.stereo.source import StereoLaser, fuse_nearest

PairMaker = Callable[..., tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]]


def frame(make_pair: PairMaker, disparity: float, stamp: float) -> StereoFrame:
    left, right = make_pair(disparity)
    image = np.concatenate([cv2.cvtColor(v, cv2.COLOR_GRAY2BGR) for v in (left, right)], axis=1)
    return StereoFrame(image=image, stamp=stamp)


def test_update_read_latest(camera: CameraModel, make_pair: PairMaker) -> None:
    with StereoLaser.from_camera_model(camera) as laser:
        assert isinstance(laser, LaserSource) and laser.name == "stereo"
        assert laser.read() is None and laser.latest_scan() is None
        first = laser.update(frame(make_pair, 20.0, stamp=10.0))
        assert first.stamp == 10.0 and laser.read() == first
        assert abs(first.laser.samples[90] - 3000) < 20
        scan = laser.latest_scan()
        assert scan is not None and scan.scan_time == 0.0
        second = laser.update(frame(make_pair, 30.0, stamp=10.1))
        assert abs(second.laser.samples[90] - 2000) < 20
        later = laser.latest_scan()
        assert later is not None and later.scan_time == pytest.approx(0.1)
        with pytest.raises(StereoScanError):
            laser.update(StereoFrame(image=np.zeros((10, 10, 3), np.uint8), stamp=11.0))
        assert laser.read() == second  # a bad frame leaves the latest scan alone
    assert laser.read() is None
    laser.close()


def test_fuse_nearest_rules() -> None:
    a = [NO_RETURN] * LASER_SAMPLES
    b = [NO_RETURN] * LASER_SAMPLES
    a[0], b[0] = 1000, 900  # both valid: the nearer
    a[1], b[1] = 800, 8190  # only a valid
    a[2], b[2] = 8183, 700  # only b valid
    a[3], b[3] = 8190, 8186  # neither: a's code
    fused = fuse_nearest(LaserData(tuple(a)), LaserData(tuple(b))).samples
    assert fused[:4] == (900, 800, 700, 8190)
    assert fused[4:] == (NO_RETURN,) * (LASER_SAMPLES - 4)


samples = st.one_of(st.integers(0, 8182), st.sampled_from([8183, 8186, 8190, 8191]))
scans = st.lists(samples, min_size=LASER_SAMPLES, max_size=LASER_SAMPLES).map(
    lambda values: LaserData(tuple(values))
)


@given(scans, scans)
def test_fuse_nearest_properties(a: LaserData, b: LaserData) -> None:
    fused = fuse_nearest(a, b)
    for x, y, z in zip(a.samples, b.samples, fused.samples, strict=True):
        valid = [v for v in (x, y) if not 8183 <= v <= 8191]
        assert z == (min(valid) if valid else x)
    assert fuse_nearest(a, a) == a
    either = a.valid() | b.valid()  # symmetric wherever one of them returned
    ab, ba = fuse_nearest(a, b).array(), fuse_nearest(b, a).array()
    assert (ab[either] == ba[either]).all()


def test_reframe_moves_points_into_the_laser_frame() -> None:
    from protocol.laserscan import LaserScan
    from server.stereo.source import reframe

    ranges = [math.inf] * 181
    ranges[90] = 1.0  # straight ahead of the camera
    ranges[10] = math.nan
    scan = LaserScan.from_ranges(ranges, angle_min=-math.pi / 2, angle_increment=math.pi / 180)
    assert reframe(scan, (0.0, 0.0)) == to_laser_data(scan)
    ahead = reframe(scan, (100.0, 0.0)).samples
    assert ahead[90] == 1100 and ahead[0] == NO_RETURN and ahead[10] == READ_ERROR
    aside = reframe(scan, (0.0, 500.0)).samples
    assert aside[90 + round(math.degrees(math.atan2(500, 1000)))] == round(math.hypot(500, 1000))
    assert aside[90] == NO_RETURN


def test_offset_laser(camera: CameraModel, make_pair: PairMaker) -> None:
    laser = StereoLaser.from_camera_model(camera, offset_mm=(100.0, 0.0))
    reading = laser.update(frame(make_pair, 20.0, stamp=1.0))
    assert abs(reading.laser.samples[90] - 3100) < 25
