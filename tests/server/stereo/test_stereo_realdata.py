"""The scan row's disparity on real Middlebury pairs (aloe, cones) against the ground truth."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from server.sources.base import CameraModel
from server.stereo.evaluate import evaluate_disparity, read_disparity
from server.stereo.scan import REDUCERS, ScanConfig, StereoScanner
from tests.conftest import real_data

pytestmark = pytest.mark.realdata

# (folder, left, right, truth, truth scale, num_disparities): PROVENANCE.md of each set
PAIRS = {
    "aloe": ("opencv_aloe_middlebury2006", "aloeL.jpg", "aloeR.jpg", "aloeGT.png", 1.0, 256),
    "cones": ("pandora_cones_middlebury2003", "left.png", "right.png", "disp_left.tif", 1.0, 64),
}
ROW_STEP = 40


def _load(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    folder, left, right, truth, scale, disparities = PAIRS[name]
    base = real_data("stereo", folder)
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # unknown TIFF tags
    images = [np.asarray(cv2.imread(str(base / f), cv2.IMREAD_GRAYSCALE)) for f in (left, right)]
    return images[0], images[1], read_disparity(base / truth, scale), disparities


def _camera(width: int, height: int) -> CameraModel:
    # no calibration comes with the pairs: a focal length that spreads the paper's window
    # over the image (the disparity check does not depend on it)
    focal = width / 2 / math.tan(0.84)
    return CameraModel(width, height, focal, focal, (width - 1) / 2, (height - 1) / 2, 100.0)


def _summary(name: str, config: ScanConfig) -> dict[str, float]:
    left, right, truth, disparities = _load(name)
    height, width = left.shape
    camera = _camera(width, height)
    known = reported = good = 0
    for row in range(30, height - 30, ROW_STEP):
        scanner = StereoScanner.from_camera_model(
            camera,
            replace(
                config, scan_row=row, num_disparities=disparities, range_min=0.0, range_max=1e6
            ),
        )
        summary = evaluate_disparity(scanner, left, right, truth).summary()
        known += summary["known"]
        reported += summary["reported"]
        good += round(summary["within"] * summary["reported"])
    return {"within": good / reported, "coverage": reported / known, "known": known}


@pytest.mark.parametrize("name", sorted(PAIRS))
@pytest.mark.parametrize("method", REDUCERS)
def test_scan_row_disparity_within_one_pixel(name: str, method: str) -> None:
    result = _summary(name, ScanConfig(method=method))  # type: ignore[arg-type]
    assert result["known"] > 500
    assert result["within"] >= 0.90, result
    assert result["coverage"] >= 0.70, result


def test_the_improvements_beat_the_papers_settings() -> None:
    for name in PAIRS:
        ours = _summary(name, ScanConfig())
        paper = _summary(name, ScanConfig.paper())
        assert ours["within"] > paper["within"] + 0.02, (name, ours, paper)
