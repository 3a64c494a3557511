"""The stereo-derived laser scan (seed 000, docs/protocol.md section 5).

A rectified pair is block-matched only in a band of rows around ``scan_row`` (the paper's
region of interest: block size + search range high, plus the pre-filter's reach so the band
gives exactly the full frame's disparities there). Each wanted bearing looks up its nearest
image column by yaw; the plausible disparities of that column in a vertical window of
``search_range`` rows become ranges, reduced to one by ``max``, ``min``, ``mean`` or
``median``. The result is a :class:`protocol.laserscan.LaserScan` with REP 117 values.

Geometry. Depth ``Z = f * B / (d + doffs)``; a column ``u`` looks along the yaw
``-atan((u - cx) / f)`` (scan convention: 0 ahead, counter-clockwise positive, so columns
right of the centre have negative angles). A planar laser at the camera's height measures
the horizontal distance to the point, ``sqrt(X**2 + Z**2) = Z / cos(yaw)``: that is the
range reported. Rays whose column cannot be matched (outside the image, or in the left band
where the right eye has no counterpart within ``num_disparities``) are not part of the scan's
window, so they become 8191 in the Morduc form.

Per bearing: any plausible range (between ``range_min`` and ``range_max``) -> the reduced
range; else a valid match farther than ``range_max`` -> ``+inf`` (no return); else one nearer
than ``range_min`` -> ``-inf``; else (no match at all: no texture, not unique, failed the
left-right check) -> ``NaN`` (invalid). Nearer than ``range_min`` the search range cannot
reach the disparity, so with ``near_check`` the band is matched again at half width (twice
the disparities): a ray whose window agrees there on a range below ``range_min`` is ``-inf``
("too near to measure", which the safety stop refuses) whatever the full-width match said.

Beyond the paper: sub-pixel disparities from the matcher's 16x fixed point (``subpixel``),
the uniqueness and texture thresholds, the matcher's left-right consistency check
(``lr_max_diff``) and SGBM as an option; ``bench/bench_stereo_accuracy.py`` measures each.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import cv2
import numpy as np
import numpy.typing as npt

from protocol.laserscan import (
    LMS200_RANGE_MAX,
    PAPER_ANGLE_INCREMENT,
    PAPER_ANGLE_MAX,
    PAPER_ANGLE_MIN,
    LaserScan,
    ray_count,
)
from server.sources.base import CameraModel, StereoFrame
from server.stereo.calibration import (
    Image,
    Rectification,
    StereoCalibration,
    load_calibration,
)

logger = logging.getLogger(__name__)

Reducer = Literal["max", "min", "mean", "median"]
REDUCERS: tuple[Reducer, ...] = get_args(Reducer)
Matcher = Literal["bm", "sgbm"]
MATCHERS: tuple[Matcher, ...] = get_args(Matcher)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_PREFILTER_REACH = 1
"""Rows StereoBM's default pre-filter (a 3x3 x-Sobel) reaches beyond a block: the band's
extra margin, so the band's disparities equal the full frame's."""
_FIXED_POINT = 16.0
"""OpenCV matchers return disparities in 1/16 pixel."""


class StereoScanError(ValueError):
    """A scan configuration or an image pair that cannot give a stereo scan."""


@dataclass(frozen=True, slots=True)
class ScanConfig:
    """How a :class:`StereoScanner` scans.

    Attributes
    ----------
    scan_row : int or None
        Rectified image row of the scan; ``None`` is the principal row (``round(cy)``).
    method : {"max", "min", "mean", "median"}
        How the plausible ranges of a bearing's vertical window become one.
    matcher : {"bm", "sgbm"}
        ``cv2.StereoBM`` (the paper's) or ``cv2.StereoSGBM``.
    block_size : int
        Matching block side (odd, 5..255); the paper's 21.
    num_disparities : int
        Disparity search range in pixels (a positive multiple of 16).
    search_range : int
        Rows of the vertical window around ``scan_row`` (odd); the paper's 9.
    subpixel : bool
        Keep the matcher's 1/16 pixel disparities (else whole pixels).
    uniqueness_ratio : int
        Percent by which the best match must beat the second (0 = off).
    texture_threshold : int
        StereoBM: minimum texture in the block (0 = off).
    lr_max_diff : int
        Left-right consistency tolerance in pixels (-1 = off).
    consensus_px : float
        A window value farther than this from the window's median disparity is not
        plausible (``inf`` = off, the paper's behaviour).
    min_support : int
        A bearing needs at least this many plausible rows of its window, else it is
        invalid (1 = any, the paper's behaviour; the default 5 is a majority of 9).
    angle_min, angle_max, angle_increment : float
        The wanted window, radians (default the paper's); rays out of the camera's view
        are cut off.
    range_min, range_max : float
        Plausible ranges in metres.
    near_check : bool
        Also match the band at half width (twice the disparities) to tell "too near to
        measure" (``-inf``) from "no match" (``NaN``) below the scanner's ``range_min``.
    """

    scan_row: int | None = None
    method: Reducer = "median"
    matcher: Matcher = "bm"
    block_size: int = 21
    num_disparities: int = 64
    search_range: int = 9
    subpixel: bool = True
    uniqueness_ratio: int = 15
    texture_threshold: int = 10
    lr_max_diff: int = 1
    consensus_px: float = 1.0
    min_support: int = 5
    angle_min: float = PAPER_ANGLE_MIN
    angle_max: float = PAPER_ANGLE_MAX
    angle_increment: float = PAPER_ANGLE_INCREMENT
    range_min: float = 0.1
    range_max: float = LMS200_RANGE_MAX
    near_check: bool = True

    def __post_init__(self) -> None:
        if self.method not in REDUCERS:
            raise StereoScanError(f"scan method {self.method!r} is not one of {REDUCERS}")
        if self.matcher not in MATCHERS:
            raise StereoScanError(f"matcher {self.matcher!r} is not one of {MATCHERS}")
        if self.block_size % 2 == 0 or not 5 <= self.block_size <= 255:
            raise StereoScanError(f"block size must be odd in 5..255, got {self.block_size}")
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise StereoScanError(
                f"num_disparities must be a positive multiple of 16, got {self.num_disparities}"
            )
        if self.search_range < 1 or self.search_range % 2 == 0:
            raise StereoScanError(f"search range must be odd and >= 1, got {self.search_range}")
        if self.scan_row is not None and self.scan_row < 0:
            raise StereoScanError(f"scan row must be >= 0, got {self.scan_row}")
        if not 0 <= self.uniqueness_ratio <= 100 or self.texture_threshold < 0:
            raise StereoScanError("uniqueness ratio must be 0..100 and texture threshold >= 0")
        if not self.consensus_px >= 0 or not 1 <= self.min_support <= self.search_range:
            raise StereoScanError(
                f"need consensus_px >= 0 and 1 <= min_support <= search_range, got "
                f"{self.consensus_px}, {self.min_support}"
            )
        if not 0 <= self.range_min < self.range_max:
            raise StereoScanError(
                f"need 0 <= range_min < range_max, got {self.range_min}, {self.range_max}"
            )
        try:
            ray_count(self.angle_min, self.angle_max, self.angle_increment)
        except ValueError as err:
            raise StereoScanError(f"bad scan window: {err}") from err

    @classmethod
    def paper(cls, **changes: Any) -> ScanConfig:
        """The paper's method: OpenCV's StereoBM defaults, no left-right check, no consensus."""
        fields: dict[str, Any] = {
            "uniqueness_ratio": 15,
            "texture_threshold": 10,
            "lr_max_diff": -1,
            "consensus_px": math.inf,
            "min_support": 1,
        }
        return cls(**(fields | changes))


def column_yaw(columns: npt.ArrayLike, focal_px: float, cx: float) -> FloatArray:
    """The scan angle each image column looks along: ``-atan((u - cx) / f)``.

    Parameters
    ----------
    columns : array_like, shape (N,)
        Column coordinates ``u`` in pixels (rectified left image).
    focal_px, cx : float
        Rectified focal length and principal point, pixels.

    Returns
    -------
    ndarray, shape (N,)
        Radians; 0 ahead, positive to the left (columns left of ``cx``).
    """
    u = np.asarray(columns, dtype=np.float64)
    return -np.arctan((u - cx) / focal_px)


def bearing_columns(
    angles: npt.ArrayLike, focal_px: float, cx: float, first: int, last: int
) -> IntArray:
    """The lookup table: for each scan angle, the column whose yaw is nearest.

    Parameters
    ----------
    angles : array_like, shape (N,)
        Wanted scan angles in radians (0 ahead, counter-clockwise positive).
    focal_px, cx : float
        Rectified focal length and principal point, pixels.
    first, last : int
        The matchable columns, inclusive.

    Returns
    -------
    ndarray, shape (N,), int64
        The column of each angle, ``-1`` where the angle is outside the matchable view by
        more than half a column.
    """
    a = np.asarray(angles, dtype=np.float64)
    u = cx - focal_px * np.tan(np.clip(a, -1.5, 1.5))
    lo = np.clip(np.floor(u), first, last).astype(np.int64)
    hi = np.clip(lo + 1, first, last)
    pick_hi = np.abs(column_yaw(hi, focal_px, cx) - a) < np.abs(column_yaw(lo, focal_px, cx) - a)
    nearest = np.where(pick_hi, hi, lo)
    in_view = (np.abs(a) < 1.5) & (u >= first - 0.5) & (u <= last + 0.5)
    return np.where(in_view, nearest, -1)


def disparity_to_range(
    disparity: npt.ArrayLike, focal_px: float, baseline_m: float, doffs: float, yaw: npt.ArrayLike
) -> FloatArray:
    """Horizontal range of matched points: ``f * B / (d + doffs) / cos(yaw)``.

    Parameters
    ----------
    disparity : array_like, shape (R, N)
        Disparities in pixels (NaN where none).
    focal_px, baseline_m, doffs : float
        Rectified focal length (px), baseline (m), principal-point offset (px).
    yaw : array_like, shape (N,)
        Yaw of each column (radians).

    Returns
    -------
    ndarray, shape (R, N)
        Metres; ``+inf`` where ``d + doffs <= 0`` (at or beyond infinity), NaN where the
        disparity is NaN.
    """
    d = np.asarray(disparity, dtype=np.float64) + doffs
    cos_yaw = np.broadcast_to(np.cos(np.asarray(yaw, dtype=np.float64)), d.shape)
    out = np.full(d.shape, np.inf)
    out[np.isnan(d)] = np.nan
    positive = d > 0
    out[positive] = focal_px * baseline_m / d[positive] / cos_yaw[positive]
    return out


def range_to_disparity(
    ranges: npt.ArrayLike, focal_px: float, baseline_m: float, doffs: float, yaw: npt.ArrayLike
) -> FloatArray:
    """Inverse of :func:`disparity_to_range` (shape (..., N) -> (..., N), px; NaN stays)."""
    r = np.asarray(ranges, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return focal_px * baseline_m / (r * np.cos(np.asarray(yaw, dtype=np.float64))) - doffs


def reduce_window(values: npt.ArrayLike, method: Reducer) -> FloatArray:
    """One value per column from the non-NaN values of a window.

    Parameters
    ----------
    values : array_like, shape (R, N)
        NaN marks values to ignore.
    method : {"max", "min", "mean", "median"}

    Returns
    -------
    ndarray, shape (N,)
        NaN where a column has no value. No warnings for empty columns.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise StereoScanError(f"values must be 2-D (rows, columns), got shape {v.shape}")
    valid = ~np.isnan(v)
    count = valid.sum(axis=0)
    out = np.full(v.shape[1], np.nan)
    has = count > 0
    if method == "max":
        out[has] = np.where(valid, v, -np.inf).max(axis=0)[has]
    elif method == "min":
        out[has] = np.where(valid, v, np.inf).min(axis=0)[has]
    elif method == "mean":
        out[has] = np.where(valid, v, 0.0).sum(axis=0)[has] / count[has]
    elif method == "median":
        ordered = np.sort(v, axis=0)  # NaN sorts last
        columns = np.nonzero(has)[0]
        low = ordered[(count[has] - 1) // 2, columns]
        high = ordered[count[has] // 2, columns]
        out[has] = (low + high) / 2
    else:
        raise StereoScanError(f"scan method {method!r} is not one of {REDUCERS}")
    return out


def consensus_window(
    disparities: npt.ArrayLike, consensus_px: float, min_support: int
) -> FloatArray:
    """Keep the window values that agree with their column's median.

    Parameters
    ----------
    disparities : array_like, shape (R, N)
        A vertical window of disparities, NaN where none.
    consensus_px : float
        Values farther than this from the column's median disparity become NaN.
    min_support : int
        Columns left with fewer values become all NaN.

    Returns
    -------
    ndarray, shape (R, N)
        A copy with the outliers and the unsupported columns as NaN.
    """
    d = np.array(disparities, dtype=np.float64)
    if math.isinf(consensus_px) and min_support <= 1:
        return d
    median = reduce_window(d, "median")
    with np.errstate(invalid="ignore"):
        keep = np.abs(d - median) <= consensus_px
    d[~keep] = np.nan
    d[:, keep.sum(axis=0) < min_support] = np.nan
    return d


def classify_ranges(
    ranges: npt.ArrayLike, range_min: float, range_max: float, method: Reducer
) -> FloatArray:
    """REP 117 ranges per bearing from a window of candidate ranges.

    Parameters
    ----------
    ranges : array_like, shape (R, N)
        Candidate ranges in metres, NaN where the matcher found nothing.
    range_min, range_max : float
        The plausible interval, metres.
    method : {"max", "min", "mean", "median"}

    Returns
    -------
    ndarray, shape (N,)
        The reduced plausible range; else ``+inf`` (a match beyond ``range_max``), else
        ``-inf`` (nearer than ``range_min``), else NaN.
    """
    r = np.asarray(ranges, dtype=np.float64)
    plausible = (r >= range_min) & (r <= range_max)
    out = reduce_window(np.where(plausible, r, np.nan), method)
    empty = np.isnan(out)
    far = (r > range_max).any(axis=0)
    near = (r < range_min).any(axis=0)
    out[empty & far] = np.inf
    out[empty & ~far & near] = -np.inf
    return out


def _grey(image: Image) -> Image:
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), np.uint8)
    raise StereoScanError(f"image must be (H, W) or (H, W, 3) uint8, got shape {image.shape}")


def _check_image(name: str, image: object, size: tuple[int, int]) -> Image:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise StereoScanError(f"{name} image must be a uint8 array")
    width, height = size
    if image.shape[:2] != (height, width):
        raise StereoScanError(
            f"{name} image is {image.shape[1]}x{image.shape[0]}, the camera is {width}x{height}"
        )
    return image


@dataclass(eq=False)
class StereoScanner:
    """Rectification, matcher and bearing lookup table for scans of one stereo head.

    Build it once (``StereoScanner(rectification, config)``, :meth:`from_camera_model`,
    :meth:`from_calibration_file`); :meth:`scan` and :meth:`scan_pair` are then cheap and
    thread-safe (one scan at a time).

    Attributes
    ----------
    rectification : Rectification
    config : ScanConfig
    scan_row : int
        The rectified row scanned.
    rows : slice
        The band of rectified rows rectified and matched.
    columns : ndarray, shape (N,), int64
        The image column of each ray of the output scan.
    angles : ndarray, shape (N,)
        The output scan's ray angles, radians.
    range_min : float
        The scan's ``range_min``: the configured one, or the range of the largest searchable
        disparity where that is farther (``f * B / (num_disparities - 1 + doffs)``).
    """

    rectification: Rectification
    config: ScanConfig = field(default_factory=ScanConfig)
    scan_row: int = field(init=False)
    rows: slice = field(init=False)
    columns: IntArray = field(init=False, repr=False)
    angles: FloatArray = field(init=False, repr=False)
    range_min: float = field(init=False)
    _yaw: FloatArray = field(init=False, repr=False)
    _window: slice = field(init=False, repr=False)
    _matcher: cv2.StereoMatcher = field(init=False, repr=False)
    _near_matcher: cv2.StereoMatcher | None = field(init=False, repr=False)
    _near_first: int = field(init=False, repr=False)
    _near_min: int = field(init=False, repr=False)
    _lock: threading.Lock = field(init=False, repr=False, default_factory=threading.Lock)

    def __post_init__(self) -> None:
        rect, cfg = self.rectification, self.config
        width, height = rect.image_size
        self.scan_row = round(rect.cy) if cfg.scan_row is None else cfg.scan_row
        half_window = cfg.search_range // 2
        margin = cfg.block_size // 2 + _PREFILTER_REACH
        lowest, highest = cfg.block_size // 2 + half_window, height - 1 - cfg.block_size // 2
        if not lowest <= self.scan_row <= highest - half_window:
            raise StereoScanError(
                f"scan row {self.scan_row} leaves no room for a {cfg.search_range}-row window "
                f"and {cfg.block_size}-px blocks in a {height}-row image: use "
                f"{lowest}..{highest - half_window}"
            )
        start = max(0, self.scan_row - half_window - margin)
        stop = min(height, self.scan_row + half_window + margin + 1)
        self.rows = slice(start, stop)
        self._window = slice(
            self.scan_row - half_window - start, self.scan_row + half_window + 1 - start
        )
        x, _, w, _ = cv2.getValidDisparityROI(
            rect.valid_roi, rect.valid_roi, 0, cfg.num_disparities, cfg.block_size
        )
        if w <= 0:
            raise StereoScanError(
                f"a {width}-px image leaves no column to match with {cfg.num_disparities} "
                f"disparities and {cfg.block_size}-px blocks"
            )
        count = ray_count(cfg.angle_min, cfg.angle_max, cfg.angle_increment)
        wanted = cfg.angle_min + np.arange(count, dtype=np.float64) * cfg.angle_increment
        lut = bearing_columns(wanted, rect.focal_px, rect.cx, int(x), int(x + w - 1))
        seen = np.nonzero(lut >= 0)[0]
        if seen.size == 0:
            raise StereoScanError(
                f"no ray of the window {cfg.angle_min:.4f}..{cfg.angle_max:.4f} rad is in the "
                f"camera's matchable view (columns {x}..{x + w - 1})"
            )
        keep = slice(int(seen[0]), int(seen[-1]) + 1)
        self.columns = lut[keep]
        self.angles = wanted[keep]
        self._yaw = column_yaw(self.columns, rect.focal_px, rect.cx)
        # nearer than the largest searchable disparity, nothing can be matched
        largest = cfg.num_disparities - 1 + rect.doffs
        nearest = rect.focal_px * self.baseline_m / largest if largest > 0 else math.inf
        self.range_min = max(cfg.range_min, nearest)
        if self.range_min >= cfg.range_max:
            raise StereoScanError(
                f"with {cfg.num_disparities} disparities nothing nearer than "
                f"{nearest:.3f} m can be matched, beyond range_max {cfg.range_max} m"
            )
        self._matcher = self._make_matcher()
        self._near_matcher, self._near_first = None, 0
        # at half width only disparities from about half the search range up can be too near
        self._near_min = 16 * max(0, (cfg.num_disparities // 2 - 16) // 16)
        if cfg.near_check and cfg.matcher == "bm":
            half_roi = (
                rect.valid_roi[0] // 2,
                rect.valid_roi[1],
                rect.valid_roi[2] // 2,
                rect.valid_roi[3],
            )
            count = cfg.num_disparities - self._near_min
            near_x, _, near_w, _ = cv2.getValidDisparityROI(
                half_roi, half_roi, self._near_min, count, cfg.block_size
            )
            if near_w > 0:
                self._near_matcher = self._make_matcher(self._near_min, count)
                self._near_first = int(near_x)
        logger.info(
            "stereo scanner: row %d, band %d..%d, %d rays %.4f..%.4f rad, columns %d..%d",
            self.scan_row,
            start,
            stop - 1,
            self.angles.size,
            self.angles[0],
            self.angles[-1],
            self.columns.min(),
            self.columns.max(),
        )

    @classmethod
    def from_camera_model(
        cls, model: CameraModel, config: ScanConfig | None = None, *, doffs: float = 0.0
    ) -> StereoScanner:
        """A scanner for an already rectified head such as the simulator's.

        ``doffs`` is the x-difference of the eyes' principal points in pixels (Middlebury).
        """
        calibration = StereoCalibration.from_camera_model(model, doffs=doffs)
        return cls(calibration.rectify(), config or ScanConfig())

    @classmethod
    def from_calibration_file(
        cls, path: str | Path, config: ScanConfig | None = None
    ) -> StereoScanner:
        """A scanner for the calibration file at ``path`` (see :mod:`.calibration`)."""
        return cls(load_calibration(path).rectify(), config or ScanConfig())

    @property
    def baseline_m(self) -> float:
        """Rectified baseline in metres."""
        return self.rectification.baseline_mm / 1000.0

    def _make_matcher(
        self, min_disparity: int = 0, num_disparities: int | None = None
    ) -> cv2.StereoMatcher:
        cfg = self.config
        matcher: cv2.StereoBM | cv2.StereoSGBM
        if cfg.matcher == "bm":
            matcher = cv2.StereoBM.create(num_disparities or cfg.num_disparities, cfg.block_size)
            matcher.setMinDisparity(min_disparity)
            matcher.setTextureThreshold(cfg.texture_threshold)
            matcher.setUniquenessRatio(cfg.uniqueness_ratio)
        else:
            area = cfg.block_size * cfg.block_size
            matcher = cv2.StereoSGBM.create(
                minDisparity=0,
                numDisparities=cfg.num_disparities,
                blockSize=cfg.block_size,
                P1=8 * area,
                P2=32 * area,
                mode=cv2.STEREO_SGBM_MODE_SGBM,
            )
            matcher.setUniquenessRatio(cfg.uniqueness_ratio)
        matcher.setDisp12MaxDiff(cfg.lr_max_diff)
        return matcher

    def match(self, left: Image, right: Image) -> FloatArray:
        """Disparities of a rectified band of rows.

        Parameters
        ----------
        left, right : ndarray, shape (h, W), uint8
            Rectified grey bands of the two eyes (not modified).

        Returns
        -------
        ndarray, shape (h, W)
            Pixels (1/16 steps with ``subpixel``, whole otherwise); NaN where no match.
        """
        with self._lock:
            raw = self._matcher.compute(left, right)
        disparity: FloatArray = np.asarray(raw, np.float64) / _FIXED_POINT
        if not self.config.subpixel:
            disparity = np.floor(disparity)
        disparity[np.asarray(raw) < 0] = np.nan
        return disparity

    def _bands(self, left: Image, right: Image) -> tuple[Image, Image]:
        size = self.rectification.image_size
        left = _check_image("left", left, size)
        right = _check_image("right", right, size)
        band_left = _grey(self.rectification.rectify_rows(left, 0, self.rows))
        band_right = _grey(self.rectification.rectify_rows(right, 1, self.rows))
        return band_left, band_right

    def too_near(self, band_left: Image, band_right: Image) -> npt.NDArray[np.bool_]:
        """Which rays see something nearer than ``range_min``, shape (N,).

        The rectified bands are matched again at half width (StereoBM, disparities from
        about half the search range up), where the search spans twice the full-width
        disparities: a ray whose window agrees (as for the scan itself) on a disparity
        beyond the full-width search range is too near to measure. Rays the half-width
        match cannot reach (the left band) are never too near; nor any with SGBM.
        """
        out = np.zeros(self.columns.size, bool)
        if self._near_matcher is None:
            return out
        cfg, rect = self.config, self.rectification
        half = (band_left.shape[1] // 2, band_left.shape[0])
        small_left = cv2.resize(band_left, half, interpolation=cv2.INTER_AREA)
        small_right = cv2.resize(band_right, half, interpolation=cv2.INTER_AREA)
        with self._lock:
            raw = np.asarray(self._near_matcher.compute(small_left, small_right))
        disparity = 2.0 * raw.astype(np.float64) / _FIXED_POINT
        disparity[raw < self._near_min * _FIXED_POINT] = np.nan  # (min - 1) * 16: no match
        columns = self.columns // 2
        reachable = (columns >= self._near_first) & (columns < half[0])
        window = disparity[self._window][:, np.clip(columns, 0, half[0] - 1)]
        agreed = consensus_window(window, 2.0 * cfg.consensus_px, cfg.min_support)
        ranges = disparity_to_range(agreed, rect.focal_px, self.baseline_m, rect.doffs, self._yaw)
        nearest = reduce_window(ranges, "median")
        with np.errstate(invalid="ignore"):
            out[:] = reachable & (nearest < self.range_min)
        return out

    def ranges_from_disparities(self, disparities: npt.ArrayLike) -> FloatArray:
        """REP 117 ranges of shape (N,) from window disparities of shape (search_range, N)."""
        rect, cfg = self.rectification, self.config
        agreed = consensus_window(disparities, cfg.consensus_px, cfg.min_support)
        candidates = disparity_to_range(
            agreed, rect.focal_px, self.baseline_m, rect.doffs, self._yaw
        )
        return classify_ranges(candidates, self.range_min, cfg.range_max, cfg.method)

    def to_disparity(self, scan: LaserScan) -> FloatArray:
        """The disparity (px) each ray's range implies at its column, shape (N,)."""
        rect = self.rectification
        return range_to_disparity(
            scan.array(), rect.focal_px, self.baseline_m, rect.doffs, self._yaw
        )

    def scan_pair(self, left: Image, right: Image, *, scan_time: float = 0.0) -> LaserScan:
        """The scan of one pair of raw images (each (H, W) or (H, W, 3), uint8)."""
        band_left, band_right = self._bands(left, right)
        window = self.match(band_left, band_right)[self._window][:, self.columns]
        ranges = self.ranges_from_disparities(window)
        ranges[self.too_near(band_left, band_right)] = -np.inf
        cfg = self.config
        return LaserScan.from_ranges(
            ranges,
            angle_min=float(self.angles[0]),
            angle_increment=cfg.angle_increment,
            angle_max=float(self.angles[-1]),
            time_increment=0.0,
            scan_time=scan_time,
            range_min=self.range_min,
            range_max=cfg.range_max,
        )

    def scan(self, frame: StereoFrame, *, scan_time: float = 0.0) -> LaserScan:
        """The scan of one side-by-side frame (left eye ``[:, :W]``, right ``[:, W:]``)."""
        image = frame.image
        width, height = self.rectification.image_size
        if image.ndim < 2 or image.shape[:2] != (height, 2 * width):
            raise StereoScanError(
                f"frame is {image.shape[1] if image.ndim > 1 else '?'}x{image.shape[0]}, "
                f"expected side by side {2 * width}x{height}"
            )
        return self.scan_pair(image[:, :width], image[:, width:], scan_time=scan_time)

    @property
    def field_of_view(self) -> tuple[float, float]:
        """``(angle_min, angle_max)`` of the rays this scanner outputs, radians."""
        return float(self.angles[0]), float(self.angles[-1])
