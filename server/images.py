"""Images the server draws: the top-down laser map and the ``laserimg`` composition."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from protocol.headers import BEARING_AHEAD, BEARING_LEFT, BEYOND_MAX, LaserData
from protocol.image import check_image

__all__ = [
    "MAP_RANGE_MM",
    "grey_stereo",
    "laser_map",
    "laserimg",
    "ring_labels",
]

MAP_RANGE_MM = float(BEYOND_MAX)
"""The map's radius in the world: the LMS200's 8.183 m."""
_BACKGROUND = (24, 24, 24)
_FREE = (40, 70, 40)
_RING = (90, 90, 90)
_RING_LABEL = (170, 170, 170)
_LABEL_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LABEL_SCALE = 0.35
_RETURN = (0, 0, 255)
_ROBOT = (255, 200, 0)


def laser_map(laser: LaserData, width: int, height: int) -> npt.NDArray[np.uint8]:
    """The top-down laser map: robot at bottom centre, the 181 returns, 1 m range rings
    labelled in metres (where the rings are far enough apart for their labels).

    Parameters
    ----------
    laser : the 181 samples; no-return codes are drawn as free space to the map's edge.
    width, height : size of the map in pixels.

    Returns
    -------
    BGR uint8 array of shape (height, width, 3).
    """
    if width < 8 or height < 8:
        raise ValueError(f"laser map must be at least 8x8 pixels, got {width}x{height}")
    image = np.full((height, width, 3), _BACKGROUND, dtype=np.uint8)
    radius_px = min(width / 2.0, float(height - 4))
    scale = radius_px / MAP_RANGE_MM
    origin = np.array([width / 2.0, height - 2.0])
    ranges = laser.ranges_mm()
    valid = ~np.isnan(ranges)
    reach = np.where(valid, ranges, MAP_RANGE_MM)
    # the robot's right is +x in the image, ahead is up
    points = np.stack(
        [
            origin[0] - BEARING_LEFT * reach * scale,
            origin[1] - BEARING_AHEAD * reach * scale,
        ],
        axis=1,
    )
    polygon = np.vstack([origin, points]).round().astype(np.int32)
    cv2.fillPoly(image, [polygon], _FREE)
    centre = tuple(origin.round().astype(int))
    for metres in range(1, int(MAP_RANGE_MM // 1000) + 1):
        axes = (round(metres * 1000 * scale), round(metres * 1000 * scale))
        cv2.ellipse(image, centre, axes, 0, 180, 360, _RING, 1)
    _label_rings(image, centre, 1000 * scale)
    hits = points[valid].round().astype(np.int64)
    inside = (hits[:, 0] >= 0) & (hits[:, 0] < width) & (hits[:, 1] >= 0) & (hits[:, 1] < height)
    hits = hits[inside]
    dots = np.zeros((height, width), dtype=np.uint8)
    dots[hits[:, 1], hits[:, 0]] = 255
    image[cv2.dilate(dots, np.ones((3, 3), np.uint8)) > 0] = _RETURN
    triangle = np.array([[-8.0, 0.0], [8.0, 0.0], [0.0, -14.0]])
    robot = (origin + triangle).round().astype(np.int32)
    cv2.fillPoly(image, [robot], _ROBOT)
    return image


def ring_labels(metre_px: float) -> list[tuple[int, str]]:
    """The rings that carry a label, as (metres, text): every ring whose label fits in the
    metre between two rings, else every second, ...; none when even that does not fit."""
    rings = int(MAP_RANGE_MM // 1000)
    (width, _), _ = cv2.getTextSize(f"{rings} m", _LABEL_FONT, _LABEL_SCALE, 1)
    every = 1
    while every * metre_px < width + 6:
        every *= 2
        if every > rings:
            return []
    return [(m, f"{m} m") for m in range(every, rings + 1, every)]


def _label_rings(image: npt.NDArray[np.uint8], centre: tuple[int, int], metre_px: float) -> None:
    """Each labelled ring's distance just inside it, on the baseline right of the robot."""
    for metres, label in ring_labels(metre_px):
        (width, _), _ = cv2.getTextSize(label, _LABEL_FONT, _LABEL_SCALE, 1)
        x = centre[0] + round(metres * metre_px) - width - 3
        cv2.putText(
            image, label, (x, centre[1] - 3), _LABEL_FONT, _LABEL_SCALE, _RING_LABEL, 1, cv2.LINE_AA
        )


def grey_stereo(stereo: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """The side-by-side stereo frame in grey scale, still 3 channels (H, 2W, 3)."""
    check_image(stereo, "stereo")
    grey = cv2.cvtColor(stereo, cv2.COLOR_BGR2GRAY)
    return np.asarray(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), dtype=np.uint8)


def laserimg(stereo: npt.NDArray[np.uint8], laser: LaserData) -> npt.NDArray[np.uint8]:
    """``laserimg.jpg``'s frame: the grey stereo image above, its width's laser map below.

    Returns a BGR uint8 array of shape (2H, 2W, 3) for a stereo frame of shape (H, 2W, 3).
    """
    grey = grey_stereo(stereo)
    height, width = grey.shape[:2]
    return np.vstack([grey, laser_map(laser, width, height)])
