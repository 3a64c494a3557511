"""The laser colour map of the thesis (4.4, figure 4.7): distances as red-to-green strips.

The kept bearings (``Lft``/``Rgt`` degrees around bearing 90) are spread over the image
width, one vertical strip each. Laser index 0 is the robot's right, so the image's left edge
shows the highest kept bearing. Each strip's colour comes from its distance ``d``::

    RED   = round(255 * (MAX - clip(d, MIN, MAX)) / (MAX - MIN))    red near, none far
    GREEN = clip(round(255 - RED / disparity), 0, 255)              green far

(``round`` is half-up). The inverse, :func:`red_to_distance`, gives back ``clip(d, MIN, MAX)``
within half a step of RED, ``(MAX - MIN) / 510`` mm. No-return codes are not coloured.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from client.fusion.options import FusionOptions
from protocol.headers import BEYOND_MAX, LASER_SAMPLES, NO_RETURN

Image = npt.NDArray[np.uint8]


def laser_array(laser_scan: Any, name: str = "laser_scan") -> npt.NDArray[np.int64]:
    """The 181 samples of ``laser_scan`` (a sequence or array of mm) as ``int64``."""
    samples = np.asarray(laser_scan)
    if samples.shape != (LASER_SAMPLES,):
        raise ValueError(f"{name} must hold {LASER_SAMPLES} samples, got shape {samples.shape}")
    if not np.issubdtype(samples.dtype, np.integer):
        raise TypeError(f"{name} must hold integer millimetres, got dtype {samples.dtype}")
    if samples.min() < 0:
        raise ValueError(f"{name} holds a negative distance {int(samples.min())}")
    return samples.astype(np.int64)


def distance_to_red(
    distance_mm: npt.ArrayLike, min_dist_mm: int, max_dist_mm: int
) -> npt.NDArray[np.uint8]:
    """RED of figure 4.7: 255 at or under ``min_dist_mm``, 0 at or beyond ``max_dist_mm``.

    Integer arithmetic, rounded half up: exact and reproducible.
    """
    span = max_dist_mm - min_dist_mm
    clipped = np.clip(np.asarray(distance_mm, dtype=np.int64), min_dist_mm, max_dist_mm)
    red = (2 * 255 * (max_dist_mm - clipped) + span) // (2 * span)
    return red.astype(np.uint8)


def red_to_green(red: npt.ArrayLike, disparity: float) -> npt.NDArray[np.uint8]:
    """GREEN of figure 4.7: ``255 - RED / disparity``, rounded half up, clipped to 0..255."""
    green = np.floor(255.0 - np.asarray(red, dtype=np.float64) / disparity + 0.5)
    return np.clip(green, 0, 255).astype(np.uint8)


def red_to_distance(
    red: npt.ArrayLike, min_dist_mm: int, max_dist_mm: int
) -> npt.NDArray[np.float64]:
    """The inverse formula (thesis 4.5, numerical distance): the distance RED stands for."""
    span = max_dist_mm - min_dist_mm
    return max_dist_mm - np.asarray(red, dtype=np.float64) * span / 255.0


@dataclass(frozen=True, slots=True)
class LaserColourMap:
    """The colour map of one eye, one entry per image column (all arrays of shape (W,)).

    ``strip`` is the column's strip (0 at the image's left edge), ``bearing`` its laser
    bearing in degrees, ``distance_mm`` the raw sample, ``valid`` False for a no-return
    code, ``red``/``green`` the strip's colour (0 where not valid).
    """

    strip: npt.NDArray[np.int64]
    bearing: npt.NDArray[np.int64]
    distance_mm: npt.NDArray[np.int64]
    valid: npt.NDArray[np.bool_]
    red: npt.NDArray[np.uint8]
    green: npt.NDArray[np.uint8]

    @property
    def width(self) -> int:
        """The image width the map spans."""
        return int(self.strip.shape[0])


def strip_of_column(width: int, strips: int) -> npt.NDArray[np.int64]:
    """Which of ``strips`` equal strips each of ``width`` columns falls in: ``x*strips//W``."""
    if strips > width:
        raise ValueError(f"{strips} laser strips do not fit in an image {width} pixels wide")
    return (np.arange(width, dtype=np.int64) * strips) // width


def laser_colour_map(laser_scan: Any, width: int, options: FusionOptions) -> LaserColourMap:
    """Build the colour map of a scan for an eye ``width`` pixels wide.

    Parameters
    ----------
    laser_scan : (181,) int
        Laser samples in mm, index = bearing (0 = the robot's right); 8183..8191 no return.
    width : int
        The eye image's width in pixels.
    options : FusionOptions
        ``laser_left_deg``/``laser_right_deg`` choose the bearings, ``min/max_laser_dist_mm``
        and ``laser_disparity`` the colours.
    """
    samples = laser_array(laser_scan)
    if width <= 0:
        raise ValueError(f"width must be positive, got {width}")
    strip = strip_of_column(width, options.kept_bearings)
    bearing = options.leftmost_bearing - strip
    distance = samples[bearing]
    valid = (distance < BEYOND_MAX) | (distance > NO_RETURN)
    red = distance_to_red(distance, options.min_laser_dist_mm, options.max_laser_dist_mm)
    green = red_to_green(red, options.laser_disparity)
    red[~valid] = 0
    green[~valid] = 0
    return LaserColourMap(strip, bearing, distance, valid, red, green)


def render_colour_map(colour_map: LaserColourMap, height: int) -> Image:
    """The colour map as a picture (thesis figure 4.6).

    Returns
    -------
    image : (height, W, 3) uint8 BGR
        Each column in its strip's colour, black where the laser had no return.
    """
    if height <= 0:
        raise ValueError(f"height must be positive, got {height}")
    row = np.zeros((colour_map.width, 3), dtype=np.uint8)
    row[:, 1] = colour_map.green
    row[:, 2] = colour_map.red
    return np.ascontiguousarray(np.broadcast_to(row, (height, colour_map.width, 3)))


def kept_bearings(options: FusionOptions) -> Sequence[int]:
    """The kept bearings from the image's left edge to its right edge."""
    return range(options.leftmost_bearing, options.leftmost_bearing - options.kept_bearings, -1)
