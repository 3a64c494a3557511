"""Stereo calibration: the file format, chessboard calibration and rectification maps.

The file is an OpenCV FileStorage document (YAML for ``.yaml``/``.yml``, also ``.xml`` or
``.json`` by extension) with the keys ``image_width``, ``image_height``, ``K1``, ``D1``,
``K2``, ``D2`` (intrinsics and distortion of the left and right eye, pixels), ``R`` and ``T``
(the right eye's pose relative to the left, as :func:`cv2.stereoCalibrate` returns it; ``T``
in millimetres, so the baseline is ``|T|``) and, optionally, ``rms_px`` (the calibration's
RMS reprojection error). OpenCV's own tools read and write it unchanged.

:class:`Rectification` turns a calibration into rectified intrinsics and the remap tables,
computed once at load; it remaps only the rows a scan needs (the paper's region of interest).
"""

from __future__ import annotations

import glob
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from server.sources.base import CameraModel

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-7)
_IDENTITY_TOLERANCE = 1e-9


class CalibrationError(ValueError):
    """A calibration file, image set or parameter that cannot give a stereo calibration."""


def _matrix(name: str, value: object, shape: tuple[int, ...]) -> FloatArray:
    array = np.array(value, dtype=np.float64)
    if array.size == math.prod(shape):
        array = array.reshape(shape)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise CalibrationError(f"calibration {name} must be finite of shape {shape}, got {value!r}")
    array.setflags(write=False)
    return array


def _distortion(name: str, value: object) -> FloatArray:
    array = np.array(value, dtype=np.float64).ravel()
    if array.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(array)):
        raise CalibrationError(
            f"calibration {name} must hold 4, 5, 8, 12 or 14 finite coefficients, got {value!r}"
        )
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Intrinsics, distortion and relative pose of a stereo head.

    Attributes
    ----------
    image_size : tuple of int
        ``(width, height)`` of one eye in pixels.
    camera_matrix_left, camera_matrix_right : ndarray, shape (3, 3)
        Pinhole intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    dist_left, dist_right : ndarray, shape (K,)
        OpenCV distortion coefficients (K = 4, 5, 8, 12 or 14).
    rotation : ndarray, shape (3, 3)
        Rotation from the left eye's frame to the right eye's.
    translation : ndarray, shape (3,)
        Translation from the left eye's frame to the right eye's, in millimetres
        (``(-B, 0, 0)`` for an ideal head of baseline ``B``).
    rms_px : float or None
        RMS reprojection error of the calibration, where known.
    """

    image_size: tuple[int, int]
    camera_matrix_left: FloatArray
    dist_left: FloatArray
    camera_matrix_right: FloatArray
    dist_right: FloatArray
    rotation: FloatArray
    translation: FloatArray
    rms_px: float | None = None

    def __post_init__(self) -> None:
        width, height = (int(v) for v in self.image_size)
        if width < 1 or height < 1:
            raise CalibrationError(
                f"calibration image size must be positive, got {self.image_size}"
            )
        object.__setattr__(self, "image_size", (width, height))
        for name in ("camera_matrix_left", "camera_matrix_right", "rotation"):
            object.__setattr__(self, name, _matrix(name, getattr(self, name), (3, 3)))
        for name in ("dist_left", "dist_right"):
            object.__setattr__(self, name, _distortion(name, getattr(self, name)))
        object.__setattr__(self, "translation", _matrix("translation", self.translation, (3,)))
        if not np.allclose(self.rotation @ self.rotation.T, np.eye(3), atol=1e-6):
            raise CalibrationError("calibration R is not a rotation matrix")
        if self.baseline_mm <= 0:
            raise CalibrationError("calibration T is zero: the two eyes coincide")

    @property
    def baseline_mm(self) -> float:
        """Distance between the two optical centres, in millimetres."""
        return float(np.linalg.norm(self.translation))

    @classmethod
    def from_camera_model(cls, model: CameraModel, doffs: float = 0.0) -> StereoCalibration:
        """An ideal rectified head (the simulator's): no distortion, R = I, T = (-B, 0, 0).

        ``doffs`` shifts the right eye's principal point by that many pixels (Middlebury's
        ``doffs``, the x-difference of the principal points of rectified images).
        """
        k = np.array([[model.fx, 0.0, model.cx], [0.0, model.fy, model.cy], [0.0, 0.0, 1.0]])
        k_right = k.copy()
        k_right[0, 2] += doffs
        return cls(
            image_size=(model.width, model.height),
            camera_matrix_left=k,
            dist_left=np.zeros(5),
            camera_matrix_right=k_right,
            dist_right=np.zeros(5),
            rotation=np.eye(3),
            translation=np.array([-model.baseline_mm, 0.0, 0.0]),
        )

    def rectify(self, alpha: float = 0.0) -> Rectification:
        """Rectified intrinsics and remap tables; see :class:`Rectification`."""
        return Rectification.from_calibration(self, alpha=alpha)


def save_calibration(calibration: StereoCalibration, path: str | Path) -> None:
    """Write ``calibration`` as an OpenCV FileStorage file (format by extension)."""
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not storage.isOpened():
        raise CalibrationError(f"cannot write calibration file {path}")
    try:
        width, height = calibration.image_size
        storage.write("image_width", width)
        storage.write("image_height", height)
        storage.write("K1", calibration.camera_matrix_left)
        storage.write("D1", calibration.dist_left.reshape(1, -1))
        storage.write("K2", calibration.camera_matrix_right)
        storage.write("D2", calibration.dist_right.reshape(1, -1))
        storage.write("R", calibration.rotation)
        storage.write("T", calibration.translation.reshape(3, 1))
        storage.write("baseline_mm", calibration.baseline_mm)
        if calibration.rms_px is not None:
            storage.write("rms_px", calibration.rms_px)
    finally:
        storage.release()


def load_calibration(path: str | Path) -> StereoCalibration:
    """Read a calibration written by :func:`save_calibration` (or by OpenCV tools)."""
    if not Path(path).is_file():
        why = "is not a file" if Path(path).exists() else "does not exist"
        raise CalibrationError(f"calibration file {path} {why}")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # the YAML parser raises either
        raise CalibrationError(
            f"calibration file {path} is not an OpenCV FileStorage file"
        ) from err
    try:
        if not storage.isOpened():
            raise CalibrationError(f"cannot read calibration file {path}")

        def node(key: str) -> Any:
            item = storage.getNode(key)
            if item.empty():
                raise CalibrationError(f"calibration file {path} lacks {key}")
            return item.real() if item.isReal() or item.isInt() else item.mat()

        rms = storage.getNode("rms_px")
        calibration = StereoCalibration(
            image_size=(int(node("image_width")), int(node("image_height"))),
            camera_matrix_left=node("K1"),
            dist_left=node("D1"),
            camera_matrix_right=node("K2"),
            dist_right=node("D2"),
            rotation=node("R"),
            translation=node("T"),
            rms_px=None if rms.empty() else float(rms.real()),
        )
    finally:
        storage.release()
    logger.info(
        "loaded calibration %s: %dx%d, baseline %.2f mm",
        path,
        *calibration.image_size,
        calibration.baseline_mm,
    )
    return calibration


@dataclass(frozen=True, eq=False)
class Rectification:
    """Rectified geometry of a stereo head and its remap tables (computed once).

    Attributes
    ----------
    calibration : StereoCalibration
        What it was computed from.
    focal_px : float
        Rectified focal length (both eyes, both axes), pixels.
    cx, cy : float
        Rectified principal point of the left eye, pixels.
    doffs : float
        ``cx_right - cx_left`` of the rectified eyes (0 unless the principal points
        differ), so depth is ``Z = focal_px * baseline_mm / (d + doffs)``.
    baseline_mm : float
        Rectified baseline in millimetres.
    valid_roi : tuple of int
        ``(x, y, w, h)`` of the left rectified image where both eyes have pixels.
    identity : bool
        True when the head is already rectified (no distortion, R = I, T along x, equal
        intrinsics but perhaps for the principal point's x, which gives ``doffs``): the
        images are used as they are, no remap.
    """

    calibration: StereoCalibration
    focal_px: float
    cx: float
    cy: float
    doffs: float
    baseline_mm: float
    valid_roi: tuple[int, int, int, int]
    identity: bool
    _maps: tuple[tuple[npt.NDArray[Any], npt.NDArray[Any]], ...] = field(repr=False)

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of one eye, pixels."""
        return self.calibration.image_size

    @classmethod
    def from_calibration(cls, calibration: StereoCalibration, alpha: float = 0.0) -> Rectification:
        """Run :func:`cv2.stereoRectify` and build the fixed-point remap tables.

        ``alpha`` is OpenCV's free scaling (0: only valid pixels, 1: all source pixels).
        An already rectified head (see :attr:`identity`) skips both.
        """
        c = calibration
        width, height = c.image_size
        if _is_rectified(c):
            k = c.camera_matrix_left
            return cls(
                calibration=c,
                focal_px=float(k[0, 0]),
                cx=float(k[0, 2]),
                cy=float(k[1, 2]),
                doffs=float(c.camera_matrix_right[0, 2] - k[0, 2]),
                baseline_mm=c.baseline_mm,
                valid_roi=(0, 0, width, height),
                identity=True,
                _maps=(),
            )
        r1, r2, p1, p2, _q, roi1, roi2 = cv2.stereoRectify(
            c.camera_matrix_left,
            c.dist_left,
            c.camera_matrix_right,
            c.dist_right,
            (width, height),
            c.rotation,
            c.translation.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=alpha,
        )
        maps = tuple(
            cv2.initUndistortRectifyMap(k, d, r, p, (width, height), cv2.CV_16SC2)
            for k, d, r, p in (
                (c.camera_matrix_left, c.dist_left, r1, p1),
                (c.camera_matrix_right, c.dist_right, r2, p2),
            )
        )
        x1, y1, w1, h1 = (int(v) for v in roi1)
        x2, y2, w2, h2 = (int(v) for v in roi2)
        x, y = max(x1, x2), max(y1, y2)
        roi = (x, y, max(0, min(x1 + w1, x2 + w2) - x), max(0, min(y1 + h1, y2 + h2) - y))
        if roi[2] == 0 or roi[3] == 0:
            roi = (0, 0, width, height)
        return cls(
            calibration=c,
            focal_px=float(p1[0, 0]),
            cx=float(p1[0, 2]),
            cy=float(p1[1, 2]),
            doffs=float(p2[0, 2] - p1[0, 2]),
            baseline_mm=float(-p2[0, 3] / p2[0, 0]),
            valid_roi=roi,
            identity=False,
            _maps=maps,
        )

    def rectify_rows(self, image: Image, eye: int, rows: slice) -> Image:
        """The rectified rows ``rows`` of one eye's image.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8
            The raw image of the left (``eye=0``) or right (``eye=1``) camera; not modified.
        eye : int
            0 for the left camera, 1 for the right.
        rows : slice
            Rectified rows wanted (``start:stop``, within ``0..H``).

        Returns
        -------
        ndarray, shape (stop - start, W) or (stop - start, W, 3), uint8
            Only those rows, remapped with the row slice of the tables (or a plain slice
            for an already rectified head).
        """
        width, height = self.image_size
        if image.shape[:2] != (height, width):
            raise CalibrationError(
                f"image is {image.shape[1]}x{image.shape[0]}, the calibration expects "
                f"{width}x{height}"
            )
        if self.identity:
            return image[rows]
        map1, map2 = self._maps[eye]
        return np.asarray(cv2.remap(image, map1[rows], map2[rows], cv2.INTER_LINEAR), np.uint8)

    def rectify(self, image: Image, eye: int) -> Image:
        """The whole rectified image of one eye (shape and dtype as ``image``)."""
        return self.rectify_rows(image, eye, slice(0, self.image_size[1]))


def _is_rectified(c: StereoCalibration) -> bool:
    """Already rectified: no distortion, R = I, T along -x, intrinsics equal but for cx."""
    t = c.translation
    k_right = c.camera_matrix_right.copy()
    k_right[0, 2] = c.camera_matrix_left[0, 2]
    return bool(
        np.allclose(c.rotation, np.eye(3), atol=_IDENTITY_TOLERANCE)
        and not np.any(c.dist_left)
        and not np.any(c.dist_right)
        and np.allclose(c.camera_matrix_left, k_right, atol=_IDENTITY_TOLERANCE)
        and abs(t[1]) <= _IDENTITY_TOLERANCE
        and abs(t[2]) <= _IDENTITY_TOLERANCE
        and t[0] < 0
    )


@dataclass(frozen=True, eq=False)
class ChessboardResult:
    """What :func:`calibrate_chessboard` found.

    Attributes
    ----------
    calibration : StereoCalibration
        The stereo calibration (``rms_px`` set to the stereo RMS).
    rms_px : float
        Stereo RMS reprojection error, pixels.
    rms_left_px, rms_right_px : float
        RMS reprojection errors of the two mono calibrations.
    pairs_used : tuple of str
        The left image of each pair in which both boards were found.
    pairs_rejected : tuple of str
        The left image of each pair in which a board was missing.
    """

    calibration: StereoCalibration
    rms_px: float
    rms_left_px: float
    rms_right_px: float
    pairs_used: tuple[str, ...]
    pairs_rejected: tuple[str, ...]


def expand_images(pattern: str) -> list[str]:
    """The image files a glob pattern (or a single path) names, sorted."""
    paths = sorted(glob.glob(pattern))
    if not paths:
        raise CalibrationError(f"no image matches {pattern!r}")
    return paths


def find_chessboard(image: Image, board: tuple[int, int]) -> npt.NDArray[np.float32] | None:
    """Sub-pixel inner corners of a chessboard, or ``None`` where it is not found.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
        Grey image (not modified).
    board : tuple of int
        Inner corners per row and per column, e.g. ``(9, 6)``.

    Returns
    -------
    ndarray, shape (board[0] * board[1], 1, 2), float32, or None
    """
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(image, board, flags=flags)
    if not found:
        return None
    refined = cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), _SUBPIX_CRITERIA)
    return np.asarray(refined, np.float32)


def calibrate_chessboard(
    left_paths: Sequence[str | Path],
    right_paths: Sequence[str | Path],
    board: tuple[int, int] = (9, 6),
    square_mm: float = 1.0,
) -> ChessboardResult:
    """Calibrate a stereo head from chessboard image pairs.

    Each eye is calibrated alone (:func:`cv2.calibrateCamera`), then the pair with its
    intrinsics fixed (:func:`cv2.stereoCalibrate`, ``CALIB_FIX_INTRINSIC``). Pairs in which
    either board is missing are left out and logged.

    Parameters
    ----------
    left_paths, right_paths : sequence of path
        Image files of the left and right camera, paired in order.
    board : tuple of int
        Inner corners per row and per column.
    square_mm : float
        Side of one square in millimetres (sets the unit of ``T``).
    """
    if len(left_paths) != len(right_paths):
        raise CalibrationError(
            f"{len(left_paths)} left images but {len(right_paths)} right images: they must pair"
        )
    if not square_mm > 0:
        raise CalibrationError(f"square size must be positive, got {square_mm}")
    grid = np.zeros((board[0] * board[1], 3), np.float32)
    grid[:, :2] = np.mgrid[0 : board[0], 0 : board[1]].T.reshape(-1, 2) * square_mm
    object_points: list[npt.NDArray[np.float32]] = []
    left_points: list[npt.NDArray[np.float32]] = []
    right_points: list[npt.NDArray[np.float32]] = []
    used: list[str] = []
    rejected: list[str] = []
    size: tuple[int, int] | None = None
    for left_path, right_path in zip(left_paths, right_paths, strict=True):
        left = _read_grey(left_path)
        right = _read_grey(right_path)
        pair_size = (left.shape[1], left.shape[0])
        if (right.shape[1], right.shape[0]) != pair_size or size not in (None, pair_size):
            raise CalibrationError(f"{left_path} and {right_path}: image sizes differ")
        size = pair_size
        left_corners = find_chessboard(left, board)
        right_corners = find_chessboard(right, board)
        if left_corners is None or right_corners is None:
            logger.warning("no %dx%d board in pair %s / %s", *board, left_path, right_path)
            rejected.append(str(left_path))
            continue
        object_points.append(grid)
        left_points.append(left_corners)
        right_points.append(right_corners)
        used.append(str(left_path))
    if size is None or len(used) < 3:
        raise CalibrationError(
            f"a {board[0]}x{board[1]} board was found in {len(used)} pairs; at least 3 are needed"
        )
    rms_left, k1, d1, _, _ = cv2.calibrateCamera(object_points, left_points, size, None, None)
    rms_right, k2, d2, _, _ = cv2.calibrateCamera(object_points, right_points, size, None, None)
    rms, k1, d1, k2, d2, rotation, translation, _, _ = cv2.stereoCalibrate(
        object_points,
        left_points,
        right_points,
        k1,
        d1,
        k2,
        d2,
        size,
        flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=_CALIB_CRITERIA,
    )
    calibration = StereoCalibration(
        image_size=size,
        camera_matrix_left=np.asarray(k1, np.float64),
        dist_left=np.asarray(d1, np.float64),
        camera_matrix_right=np.asarray(k2, np.float64),
        dist_right=np.asarray(d2, np.float64),
        rotation=np.asarray(rotation, np.float64),
        translation=np.asarray(translation, np.float64),
        rms_px=float(rms),
    )
    logger.info(
        "calibrated %d pairs: RMS %.3f px, baseline %.3f mm",
        len(used),
        rms,
        calibration.baseline_mm,
    )
    return ChessboardResult(
        calibration=calibration,
        rms_px=float(rms),
        rms_left_px=float(rms_left),
        rms_right_px=float(rms_right),
        pairs_used=tuple(used),
        pairs_rejected=tuple(rejected),
    )


def _read_grey(path: str | Path) -> Image:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise CalibrationError(f"cannot read image {path}")
    return np.asarray(image, np.uint8)
