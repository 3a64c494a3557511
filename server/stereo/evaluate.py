"""The stereo scan against a ground-truth disparity map (``morduc-stereo eval``, the tests)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from server.stereo.calibration import Image
from server.stereo.scan import FloatArray, IntArray, StereoScanError, StereoScanner


def read_disparity(path: str | Path, scale: float = 1.0) -> FloatArray:
    """A ground-truth disparity image in pixels, NaN where unknown (stored 0).

    Parameters
    ----------
    path : path
        Any image OpenCV reads unchanged (8/16-bit PNG, float TIFF, PFM).
    scale : float
        Stored value per pixel of disparity (Middlebury 2003 PNGs: 4; aloe: 1).

    Returns
    -------
    ndarray, shape (H, W)
    """
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2:
        raise StereoScanError(f"cannot read {path} as a one-channel disparity image")
    if not scale > 0:
        raise StereoScanError(f"disparity scale must be positive, got {scale}")
    disparity = np.asarray(raw, np.float64) / scale
    disparity[~np.isfinite(disparity) | (disparity <= 0)] = np.nan
    return disparity


@dataclass(frozen=True, eq=False)
class DisparityEvaluation:
    """Per-bearing disparities of one scan beside the truth at the scan row.

    Attributes
    ----------
    angles : ndarray, shape (N,)
        Ray angles, radians.
    columns : ndarray, shape (N,), int64
        Image column of each ray.
    truth : ndarray, shape (N,)
        True disparity at (scan row, column), px; NaN where unknown.
    estimate : ndarray, shape (N,)
        The disparity the scan's range implies, px; NaN where the scan has no finite range.
    tolerance_px : float
        What counts as right.
    """

    angles: FloatArray
    columns: IntArray
    truth: FloatArray
    estimate: FloatArray
    tolerance_px: float = 1.0

    @property
    def error(self) -> FloatArray:
        """``estimate - truth`` in pixels, shape (N,), NaN where either is missing."""
        return self.estimate - self.truth

    def summary(self) -> dict[str, Any]:
        """Counts and fractions, JSON-ready.

        ``within`` is the fraction of bearings with known truth *and* a finite scan range
        whose disparity is within ``tolerance_px``; ``coverage`` the fraction of bearings
        with known truth that have a finite range; ``within_of_known`` their product (a
        missing range counted as wrong).
        """
        known = ~np.isnan(self.truth)
        reported = known & ~np.isnan(self.estimate)
        good = reported & (np.abs(np.nan_to_num(self.error, nan=np.inf)) <= self.tolerance_px)
        n_known, n_reported, n_good = int(known.sum()), int(reported.sum()), int(good.sum())
        errors = np.abs(self.error[reported])
        return {
            "bearings": int(self.angles.size),
            "known": n_known,
            "reported": n_reported,
            "within": n_good / n_reported if n_reported else 0.0,
            "coverage": n_reported / n_known if n_known else 0.0,
            "within_of_known": n_good / n_known if n_known else 0.0,
            "median_abs_error_px": float(np.median(errors)) if errors.size else None,
            "tolerance_px": self.tolerance_px,
        }


def evaluate_disparity(
    scanner: StereoScanner,
    left: Image,
    right: Image,
    truth: npt.ArrayLike,
    tolerance_px: float = 1.0,
) -> DisparityEvaluation:
    """Scan one rectified pair and compare each bearing's disparity with the truth.

    Parameters
    ----------
    scanner : StereoScanner
        Built for the pair's (already rectified) geometry.
    left, right : ndarray, shape (H, W) or (H, W, 3), uint8
        The pair.
    truth : array_like, shape (H, W)
        Left-view disparity in pixels, NaN where unknown (see :func:`read_disparity`).
    """
    gt = np.asarray(truth, dtype=np.float64)
    width, height = scanner.rectification.image_size
    if gt.shape != (height, width):
        raise StereoScanError(
            f"truth is {gt.shape[1]}x{gt.shape[0]}, the images are {width}x{height}"
        )
    scan = scanner.scan_pair(left, right)
    estimate = scanner.to_disparity(scan)
    estimate[~np.isfinite(scan.array())] = np.nan
    return DisparityEvaluation(
        angles=scanner.angles.copy(),
        columns=scanner.columns.copy(),
        truth=gt[scanner.scan_row, scanner.columns],
        estimate=estimate,
        tolerance_px=tolerance_px,
    )
