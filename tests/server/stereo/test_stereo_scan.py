"""StereoScanner on synthetic pairs of known disparity: ranges, window, ROI, REP 117."""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from protocol.headers import NO_RETURN
from protocol.laserscan import PAPER_ANGLE_INCREMENT, PAPER_ANGLE_MAX, PAPER_ANGLE_MIN, READ_ERROR
from server.sources.base import CameraModel, StereoFrame
from server.stereo.scan import (
    REDUCERS,
    ScanConfig,
    StereoScanError,
    StereoScanner,
    column_yaw,
)

PairMaker = Callable[..., tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]]

FB = 60.0  # f * B in px m for the CAMERA fixture


def full_frame_disparity(
    scanner: StereoScanner, left: npt.NDArray[np.uint8], right: npt.NDArray[np.uint8]
) -> npt.NDArray[np.float64]:
    """The slow way, as an oracle: both grey eyes rectified whole, then matched whole."""
    rect = scanner.rectification
    every = slice(0, rect.image_size[1])
    whole = [rect.rectify_rows(image, eye, every) for eye, image in enumerate((left, right))]
    return np.asarray(scanner.match(whole[0], whole[1]), np.float64)


def horizontal(scanner: StereoScanner, ranges: np.ndarray) -> np.ndarray:
    """Depth Z of each ray: range * cos(yaw of its column)."""
    return ranges * np.cos(
        column_yaw(scanner.columns, scanner.rectification.focal_px, scanner.rectification.cx)
    )


@pytest.mark.parametrize("disparity", [12.0, 20.25, 37.5])
def test_plane_gives_its_range_on_every_bearing(
    camera: CameraModel, make_pair: PairMaker, disparity: float
) -> None:
    scanner = StereoScanner.from_camera_model(camera)
    left, right = make_pair(disparity)
    scan = scanner.scan_pair(left, right)
    ranges = scan.array()
    assert np.isfinite(ranges).mean() > 0.95
    depth = horizontal(scanner, ranges[np.isfinite(ranges)])
    expected = FB / disparity
    assert np.median(np.abs(depth - expected)) / expected < 0.003
    # the range is along the ray: an oblique bearing is farther than the plane's depth
    edge = int(np.nanargmax(np.abs(scanner.angles)))
    assert ranges[edge] == pytest.approx(expected / math.cos(abs(scanner.angles[edge])), rel=0.02)


def test_whole_pixel_disparities_without_subpixel(
    camera: CameraModel, make_pair: PairMaker
) -> None:
    scanner = StereoScanner.from_camera_model(camera, ScanConfig(subpixel=False))
    left, right = make_pair(20.5)
    disparity = scanner.to_disparity(scanner.scan_pair(left, right))
    finite = disparity[np.isfinite(disparity)]
    np.testing.assert_allclose(finite, np.round(finite), atol=1e-9)
    assert set(np.round(finite)) <= {20.0, 21.0}


def test_step_scene_near_left_far_right(camera: CameraModel, make_pair: PairMaker) -> None:
    d = np.where(np.arange(camera.width) < 320, 30.0, 15.0)
    scanner = StereoScanner.from_camera_model(camera)
    scan = scanner.scan_pair(*make_pair(d))
    depth = horizontal(scanner, scan.array())
    away = np.abs(scanner.columns - 320) > 25
    left_half = away & (scanner.columns < 320)  # left image half = positive angles
    right_half = away & (scanner.columns >= 320)
    assert (scanner.angles[left_half] > 0).all()
    np.testing.assert_allclose(depth[left_half], FB / 30.0, rtol=0.01)
    np.testing.assert_allclose(depth[right_half], FB / 15.0, rtol=0.01)


@pytest.mark.parametrize("method", REDUCERS)
def test_each_reducer_on_a_plane(camera: CameraModel, make_pair: PairMaker, method: str) -> None:
    for config in (ScanConfig(method=method), ScanConfig.paper(method=method)):  # type: ignore[arg-type]
        scanner = StereoScanner.from_camera_model(camera, config)
        ranges = scanner.scan_pair(*make_pair(24.0)).array()
        depth = horizontal(scanner, ranges[np.isfinite(ranges)])
        assert np.median(np.abs(depth - FB / 24.0)) < 0.01


def test_sgbm_option(camera: CameraModel, make_pair: PairMaker) -> None:
    scanner = StereoScanner.from_camera_model(camera, ScanConfig(matcher="sgbm"))
    ranges = scanner.scan_pair(*make_pair(18.0)).array()
    depth = horizontal(scanner, ranges[np.isfinite(ranges)])
    assert depth.size > 0.9 * ranges.size
    assert np.median(np.abs(depth - FB / 18.0)) < 0.02


def test_band_matches_full_frame(camera: CameraModel, make_pair: PairMaker) -> None:
    scanner = StereoScanner.from_camera_model(camera, ScanConfig(scan_row=300))
    assert scanner.rows.stop - scanner.rows.start >= 21 + 9
    left, right = make_pair(22.0, seed=3)
    full = full_frame_disparity(scanner, left, right)[296:305][:, scanner.columns]
    expected = scanner.ranges_from_disparities(full)
    assert np.isfinite(expected).mean() > 0.9
    np.testing.assert_array_equal(scanner.scan_pair(left, right).array(), expected)


def test_window_is_the_papers_clipped_to_the_view(camera: CameraModel) -> None:
    scanner = StereoScanner.from_camera_model(camera)
    low, high = scanner.field_of_view
    assert PAPER_ANGLE_MIN <= low < high <= PAPER_ANGLE_MAX
    steps = (scanner.angles - PAPER_ANGLE_MIN) / PAPER_ANGLE_INCREMENT
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)  # on the paper's grid
    # the left image border cannot be matched (no right pixel within num_disparities)
    assert scanner.columns.max() <= camera.width - 1 - 21 // 2
    assert scanner.columns.min() >= 64 - 1 + 21 // 2
    wide = CameraModel(640, 480, 250.0, 250.0, 319.5, 239.5, 120.0)  # sees past the window
    wide_scanner = StereoScanner.from_camera_model(wide)
    assert wide_scanner.field_of_view[0] == pytest.approx(PAPER_ANGLE_MIN)


def test_morduc_form_has_8191_outside_the_view(camera: CameraModel, make_pair: PairMaker) -> None:
    scanner = StereoScanner.from_camera_model(camera)
    laser = scanner.scan_pair(*make_pair(20.0)).to_laser_data()
    low, high = (math.degrees(a) + 90 for a in scanner.field_of_view)
    raw = laser.array()
    outside = (np.arange(181) < math.floor(low)) | (np.arange(181) > math.ceil(high))
    assert (raw[outside] == NO_RETURN).all()
    inside = raw[~outside]
    assert np.median(inside[inside < 8183]) == pytest.approx(3000 / np.cos(0), rel=0.05)
    assert laser.samples[90] == pytest.approx(3000, abs=15)  # straight ahead: Z itself


def test_rep117_far_and_textureless(camera: CameraModel, make_pair: PairMaker) -> None:
    scanner = StereoScanner.from_camera_model(camera)
    far = scanner.scan_pair(*make_pair(3.0)).array()  # 20 m, beyond range_max
    assert np.isposinf(far).mean() > 0.9
    blank = np.full((480, 640), 128, np.uint8)
    flat = scanner.scan_pair(blank, blank)
    assert np.isnan(flat.array()).all()
    raw = flat.to_laser_data().array()
    assert set(raw.tolist()) == {NO_RETURN, READ_ERROR}


def test_scan_side_by_side_frame(camera: CameraModel, make_pair: PairMaker) -> None:
    left, right = make_pair(25.0)
    image = np.concatenate([cv2.cvtColor(v, cv2.COLOR_GRAY2BGR) for v in (left, right)], axis=1)
    scanner = StereoScanner.from_camera_model(camera)
    from_frame = scanner.scan(StereoFrame(image=image, stamp=1.0), scan_time=0.1)
    from_pair = scanner.scan_pair(left, right)
    np.testing.assert_allclose(from_frame.array(), from_pair.array(), rtol=0.01)
    assert from_frame.scan_time == 0.1
    with pytest.raises(StereoScanError, match="side by side 1280x480"):
        scanner.scan(StereoFrame(image=image[:, :640], stamp=1.0))
    with pytest.raises(StereoScanError, match="left image is 320x240"):
        scanner.scan_pair(left[:240, :320], right)


def test_inputs_are_not_modified(camera: CameraModel, make_pair: PairMaker) -> None:
    left, right = make_pair(25.0)
    before = left.copy(), right.copy()
    StereoScanner.from_camera_model(camera).scan_pair(left, right)
    np.testing.assert_array_equal(left, before[0])
    np.testing.assert_array_equal(right, before[1])


@pytest.mark.parametrize("row", [0, 13, 466, 479])
def test_scan_row_needs_room(camera: CameraModel, row: int) -> None:
    with pytest.raises(StereoScanError, match="scan row"):
        StereoScanner.from_camera_model(camera, ScanConfig(scan_row=row))


def test_no_ray_in_view() -> None:
    narrow = CameraModel(640, 480, 5000.0, 5000.0, 319.5, 239.5, 120.0)
    config = ScanConfig(angle_min=0.5, angle_max=0.7)
    with pytest.raises(StereoScanError, match="no ray"):
        StereoScanner.from_camera_model(narrow, config)
