"""Calibration: the real chessboard set, the file format, rectification of a band of rows."""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
import pytest

from server.sources.base import CameraModel
from server.stereo.calibration import (
    CalibrationError,
    ChessboardResult,
    StereoCalibration,
    calibrate_chessboard,
    expand_images,
    load_calibration,
    save_calibration,
)
from server.stereo.scan import StereoScanner
from tests.conftest import real_data

SQUARE_MM = 25.0


@functools.cache
def _calibrate(folder: Path) -> ChessboardResult:
    return calibrate_chessboard(
        expand_images(str(folder / "left*.jpg")),
        expand_images(str(folder / "right*.jpg")),
        (9, 6),
        SQUARE_MM,
    )


@pytest.fixture
def board_folder() -> Path:
    return real_data("stereo", "opencv_chessboard_stereo_calib")


@pytest.fixture
def chessboard(board_folder: Path) -> ChessboardResult:
    """The real set's calibration (computed once per session)."""
    return _calibrate(board_folder)


@pytest.mark.realdata
def test_real_set_rms_below_half_a_pixel(chessboard: ChessboardResult) -> None:
    assert len(chessboard.pairs_used) == 13 and not chessboard.pairs_rejected
    assert chessboard.rms_px < 0.5
    c = chessboard.calibration
    assert c.baseline_mm == pytest.approx(3.345 * SQUARE_MM, rel=0.02)
    assert c.translation[0] < 0  # the right eye sits on the left eye's +x: T = (-B, ., .)
    assert c.camera_matrix_left[0, 0] == pytest.approx(536.0, rel=0.01)


@pytest.mark.realdata
@pytest.mark.parametrize("suffix", [".yaml", ".json", ".xml"])
def test_file_round_trip(chessboard: ChessboardResult, tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"calib{suffix}"
    save_calibration(chessboard.calibration, path)
    back = load_calibration(path)
    original = chessboard.calibration
    assert back.image_size == original.image_size == (640, 480)
    assert back.rms_px == pytest.approx(chessboard.rms_px)
    for name in ("camera_matrix_left", "dist_left", "camera_matrix_right", "dist_right"):
        np.testing.assert_allclose(getattr(back, name), getattr(original, name))
    np.testing.assert_allclose(back.rotation, original.rotation)
    np.testing.assert_allclose(back.translation, original.translation)


@pytest.mark.realdata
def test_rectified_rows_equal_the_full_rectification(
    chessboard: ChessboardResult, board_folder: Path
) -> None:
    rect = chessboard.calibration.rectify()
    assert not rect.identity and rect.doffs == pytest.approx(0.0, abs=1e-9)
    assert rect.baseline_mm == pytest.approx(chessboard.calibration.baseline_mm, rel=1e-6)
    image = np.asarray(cv2.imread(str(board_folder / "left01.jpg")), np.uint8)
    full = rect.rectify(image, 0)
    np.testing.assert_array_equal(rect.rectify_rows(image, 0, slice(200, 240)), full[200:240])
    # rectification makes the board's corners of one row share an image row in both eyes
    right = np.asarray(cv2.imread(str(board_folder / "right01.jpg")), np.uint8)
    grey = [
        cv2.cvtColor(rect.rectify(v, eye), cv2.COLOR_BGR2GRAY)
        for eye, v in enumerate((image, right))
    ]
    found = [cv2.findChessboardCorners(g, (9, 6)) for g in grey]
    assert found[0][0] and found[1][0]
    dy = found[0][1].reshape(-1, 2)[:, 1] - found[1][1].reshape(-1, 2)[:, 1]
    assert np.abs(dy).max() < 1.0
    scanner = StereoScanner(rect)
    assert scanner.columns.size > 50


def test_camera_model_export_is_identity(tmp_path: Path) -> None:
    model = CameraModel(640, 480, 500.0, 501.0, 320.0, 240.0, 120.0)
    path = tmp_path / "sim.yaml"
    save_calibration(StereoCalibration.from_camera_model(model), path)
    calib = load_calibration(path)
    assert calib.baseline_mm == pytest.approx(120.0)
    np.testing.assert_array_equal(calib.translation, [-120.0, 0.0, 0.0])
    rect = calib.rectify()
    assert rect.identity
    assert (rect.focal_px, rect.cx, rect.cy, rect.doffs) == (500.0, 320.0, 240.0, 0.0)
    image = np.arange(480 * 640, dtype=np.uint32).astype(np.uint8).reshape(480, 640)
    np.testing.assert_array_equal(rect.rectify_rows(image, 1, slice(10, 20)), image[10:20])
    shifted = StereoCalibration.from_camera_model(model, doffs=7.5).rectify()
    assert shifted.identity and shifted.doffs == 7.5


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="does not exist"):
        load_calibration(tmp_path / "missing.yaml")
    partial = tmp_path / "partial.yaml"
    partial.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(CalibrationError, match="lacks K1"):
        load_calibration(partial)
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("this: [is: not")
    with pytest.raises(CalibrationError):
        load_calibration(garbage)


def test_bad_calibration_values() -> None:
    k = np.eye(3)
    with pytest.raises(CalibrationError, match="rotation matrix"):
        StereoCalibration(
            (640, 480), k, np.zeros(5), k, np.zeros(5), 2 * np.eye(3), np.array([-1.0, 0, 0])
        )
    with pytest.raises(CalibrationError, match="T is zero"):
        StereoCalibration((640, 480), k, np.zeros(5), k, np.zeros(5), np.eye(3), np.zeros(3))
    with pytest.raises(CalibrationError, match="camera_matrix_left"):
        StereoCalibration((640, 480), np.eye(2), np.zeros(5), k, np.zeros(5), np.eye(3), np.ones(3))
    with pytest.raises(CalibrationError, match="coefficients"):
        StereoCalibration((640, 480), k, np.zeros(3), k, np.zeros(5), np.eye(3), np.ones(3))


def test_calibrate_needs_boards(tmp_path: Path) -> None:
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((120, 160), 200, np.uint8))
    with pytest.raises(CalibrationError, match="found in 0 pairs"):
        calibrate_chessboard([blank] * 3, [blank] * 3)
    with pytest.raises(CalibrationError, match="must pair"):
        calibrate_chessboard([blank], [])
    with pytest.raises(CalibrationError, match="no image matches"):
        expand_images(str(tmp_path / "nothing*.jpg"))
