"""Synthetic stereo pairs with known disparity, for the stereo scan tests."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from server.sources.base import CameraModel

Pair = tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]
PairMaker = Callable[..., Pair]

CAMERA = CameraModel(
    width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5, baseline_mm=120.0
)
"""A 640x480 head, f = 500 px, B = 120 mm: f * B = 60 px m."""


def textured_pair(
    disparity: npt.ArrayLike, height: int = 480, width: int = 640, seed: int = 0
) -> Pair:
    """A random-texture pair whose right image is the left shifted by ``disparity`` px.

    ``disparity`` is a scalar or, shape (W,), one value per left column (fronto-parallel
    strips; a strip's right image is drawn at its own shift, near strips over far ones).
    """
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(
        (rng.random((height, width + 400)) * 255).astype(np.uint8), (0, 0), 1.0
    )
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    left = cv2.remap(texture, xs + 200, ys, cv2.INTER_LINEAR)
    d = np.broadcast_to(np.asarray(disparity, dtype=np.float32), (width,))
    right = np.zeros_like(left)
    depth = np.full(width, -np.inf, np.float32)
    for value in np.unique(d):  # far (small d) first, nearer strips painted over
        columns = np.nonzero(d == value)[0]
        shifted = cv2.remap(texture, xs + 200 + value, ys, cv2.INTER_LINEAR)
        # right column x shows the left column x + value
        target = columns - value
        inside = (target >= 0) & (target <= width - 1)
        lo = np.floor(target[inside]).astype(int)
        for col in np.unique(np.clip(np.concatenate([lo, lo + 1]), 0, width - 1)):
            if value >= depth[col]:
                right[:, col] = shifted[:, col]
                depth[col] = value
    return np.asarray(left, np.uint8), np.asarray(right, np.uint8)


@pytest.fixture
def camera() -> CameraModel:
    return CAMERA


@pytest.fixture
def make_pair() -> PairMaker:
    return textured_pair
