"""The fusion algorithm of the thesis (4.5): laser colours, surfaces, lines and distances.

Scanning the edge image from the bottom, the lowest edge pixel of each column is the base
of the obstacle that column sees. Edge pixels take the colour map's colour at their column,
added (saturating, scaled by alpha) to the red and green of the original pixels; the
obstacle's surface is filled from its base up to the set height. Lines run from the robot's
centre (the bottom middle of the image) to the base of each strip's obstacle, coloured like
it, grouped into objects where neighbouring laser distances differ by less than the threshold;
each group is labelled with its nearest laser distance. The thesis read the label back from the
colour by the inverse formula; that is the laser's distance only within the colour scale (and
within half a step of RED), so an obstacle beyond ``max_laser_dist_mm`` would read as being at
it: ``max_laser_dist_mm`` caps the colour scale, never the distance shown.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import numpy.typing as npt

from client.fusion.colormap import LaserColourMap, laser_array, laser_colour_map, red_to_distance
from client.fusion.edges import fusion_edges
from client.fusion.options import FusionOptions
from protocol.image import Image, check_image

if TYPE_CHECKING:
    from client.fusion.registered import OutOfView

LABEL_FONT = cv2.FONT_HERSHEY_SIMPLEX
LABEL_SCALE = 0.4
LABEL_GAP_PX = 4
"""Space between a group's line end and the bottom of its label."""


@dataclass(frozen=True, slots=True)
class ObstacleLine:
    """One line from the robot's centre to the base of the obstacle seen in one strip.

    ``column``/``row`` is the end pixel; ``red``/``green`` the strip's colour; ``laser_mm``
    the raw sample (what the label says) and ``distance_mm`` the distance the colour stands for
    (recovered from ``red``: capped to the colour scale).
    """

    strip: int
    bearing: int
    column: int
    row: int
    red: int
    green: int
    laser_mm: int
    distance_mm: float


@dataclass(frozen=True, slots=True)
class ObstacleGroup:
    """Neighbouring lines towards one object, with the label drawn at its end."""

    lines: tuple[ObstacleLine, ...]
    distance_mm: float
    """The nearest laser distance of the group (its label), mm."""
    label: str
    label_origin: tuple[int, int]
    """Bottom-left corner of the label text, (x, y) pixels."""

    @property
    def bearings(self) -> tuple[int, int]:
        """The group's bearings from its left end to its right end."""
        return self.lines[0].bearing, self.lines[-1].bearing

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary."""
        left, right = self.bearings
        return {
            "bearings_deg": [left, right],
            "lines": len(self.lines),
            "distance_mm": round(self.distance_mm, 1),
            "laser_min_mm": min(line.laser_mm for line in self.lines),
            "label": self.label,
        }


@dataclass(frozen=True, slots=True)
class FusedEye:
    """One augmented eye and what the fusion found in it."""

    image: Image
    """(H, W, 3) uint8 BGR: the augmented image."""
    edges: Image
    """(H, W) uint8: the dilated Canny edges the fusion used."""
    colour_map: LaserColourMap
    groups: tuple[ObstacleGroup, ...]
    out_of_view: OutOfView | None = None
    """The registered method's nearest return outside the eye's view (the thesis has none)."""


def robot_centre(height: int, width: int) -> tuple[int, int]:
    """Where the robot is in the image: the bottom middle pixel, (x, y)."""
    return width // 2, height - 1


def _row_type(height: int, *, signed: bool) -> type[np.integer[Any]]:
    """The narrowest integer holding every row number (and -1) of an image ``height`` tall:
    the per-pixel row arithmetic touches a quarter of the memory int64 would."""
    if height < 2**15:
        return np.int16 if signed else np.uint16
    return np.int32 if signed else np.uint32


def rows_between(
    rows: slice, top: npt.NDArray[np.integer[Any]], bottom: npt.NDArray[np.integer[Any]]
) -> npt.NDArray[np.bool_]:
    """Which pixels of rows ``rows.start..rows.stop-1`` lie in their column's run
    ``top..bottom`` (inclusive; empty where ``top > bottom``): (rows, W) bool.

    One subtraction and one unsigned comparison per pixel, in the narrowest integers.
    """
    reach = 2 * max(rows.stop, int(np.max(np.abs(top), initial=0)), int(np.max(bottom, initial=0)))
    signed, unsigned = _row_type(reach, signed=True), _row_type(reach, signed=False)
    empty = top > bottom
    start = np.where(empty, np.iinfo(signed).max, top).astype(signed)
    span = np.where(empty, 0, bottom - top).astype(unsigned)
    numbers = np.arange(rows.start, rows.stop, dtype=signed)[:, None]
    inside: npt.NDArray[np.bool_] = (numbers - start).view(unsigned) <= span
    return inside


def lowest_rows(found: npt.NDArray[np.bool_], first_row: int = 0) -> npt.NDArray[np.int64]:
    """The lowest row of each column where ``found`` (rows numbered from ``first_row``),
    -1 where none: (W,) int64."""
    height = found.shape[0]
    numbered = np.empty(found.shape, dtype=_row_type(first_row + height + 1, signed=False))
    np.multiply(
        found,
        np.arange(first_row + 1, first_row + height + 1, dtype=numbered.dtype)[:, None],
        out=numbered,
    )
    lowest: npt.NDArray[np.int64] = numbered.max(axis=0, initial=0).astype(np.int64) - 1
    return lowest


def obstacle_bases(
    edges: Image, map_top_px: int = 0
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """Scan the edge image from the bottom: the lowest edge pixel of each column.

    Parameters
    ----------
    edges : (H, W) uint8
        Non-zero on an edge.
    map_top_px : int
        Rows above it are outside the colour map and ignored.

    Returns
    -------
    base_row : (W,) int64
        Row of the lowest edge pixel of each column, -1 where there is none.
    found : (W,) bool
        Whether the column has an edge pixel at or below ``map_top_px``.
    """
    check_image(edges, "edges", channels=None)
    height = edges.shape[0]
    top = min(max(map_top_px, 0), height)
    if top == height:
        return np.full(edges.shape[1], -1, dtype=np.int64), np.zeros(edges.shape[1], dtype=bool)
    base_row = lowest_rows(edges[top:] != 0, top)
    return base_row, base_row >= 0


def _coloured_rows(
    edges: Image,
    base_row: npt.NDArray[np.int64],
    valid: npt.NDArray[np.bool_],
    top: int,
    surface_height_px: int,
) -> npt.NDArray[np.uint8]:
    """The colour mask of rows ``top`` and below, non-zero where coloured: (H - top, W) uint8."""
    height = edges.shape[0]
    surface = min(max(surface_height_px, 0), height)
    band = rows_between(slice(top, height), base_row - surface + 1, base_row)
    mask: npt.NDArray[np.uint8] = band.view(np.uint8)
    np.bitwise_or(mask, edges[top:], out=mask)
    mask &= np.where(valid, np.uint8(255), np.uint8(0))
    return mask


def _colour_mask(
    edges: Image,
    base_row: npt.NDArray[np.int64],
    colour_map: LaserColourMap,
    options: FusionOptions,
) -> npt.NDArray[np.bool_]:
    """The pixels the colour map is added to: edge pixels and the obstacles' surfaces.

    Only columns whose strip has a laser return, only rows from ``map_top_px`` down. A
    surface runs from the column's base edge pixel up ``surface_height_px`` rows.

    Returns
    -------
    mask : (H, W) bool
    """
    height, width = edges.shape
    top = min(max(options.map_top_px, 0), height)
    mask = np.zeros((height, width), dtype=bool)
    rows = _coloured_rows(edges, base_row, colour_map.valid, top, options.surface_height_px)
    mask[top:] = rows != 0
    return mask


def added_colours(colour_map: LaserColourMap, alpha: float) -> npt.NDArray[np.uint8]:
    """The BGR added at each column: the map's red and green scaled by ``alpha``, half up.

    Returns
    -------
    colours : (W, 3) uint8
    """
    colours = np.zeros((colour_map.width, 3), dtype=np.uint8)
    colours[:, 1] = np.floor(colour_map.green * alpha + 0.5).astype(np.uint8)
    colours[:, 2] = np.floor(colour_map.red * alpha + 0.5).astype(np.uint8)
    return colours


def _add_to_rows(
    out: Image, top: int, mask: npt.NDArray[np.uint8], colours: npt.NDArray[np.uint8]
) -> None:
    """Add (saturating) ``colours`` of each column to the pixels of ``out`` from row ``top``
    down where ``mask`` is non-zero, in place."""
    region = out[top:]
    layer = np.empty_like(region)
    layer[:] = colours
    cv2.add(region, layer, dst=region, mask=mask)


def obstacle_lines(
    base_row: npt.NDArray[np.int64],
    found: npt.NDArray[np.bool_],
    colour_map: LaserColourMap,
    options: FusionOptions,
) -> list[ObstacleLine]:
    """One line per strip whose obstacle's laser distance is within ``max_line_dist_mm``, left
    to right.

    A strip's line ends at its lowest base edge pixel (the leftmost one on a tie); strips
    without a return or without an edge get none.
    """
    width = colour_map.width
    strips = options.kept_bearings
    columns = np.arange(width, dtype=np.int64)
    eligible = found & colour_map.valid
    key = np.where(eligible, base_row * width + (width - 1 - columns), -1)
    starts = np.searchsorted(colour_map.strip, np.arange(strips))
    best = np.maximum.reduceat(key, starts)
    red = colour_map.red[starts]
    distance = red_to_distance(red, options.min_laser_dist_mm, options.max_laser_dist_mm)
    laser_mm = colour_map.distance_mm[starts]
    chosen = np.flatnonzero((best >= 0) & (laser_mm <= options.max_line_dist_mm))
    columns = width - 1 - best[chosen] % width
    # one conversion per array, not per line
    rows_of = zip(
        chosen.tolist(),
        colour_map.bearing[columns].tolist(),
        columns.tolist(),
        (best[chosen] // width).tolist(),
        red[chosen].tolist(),
        colour_map.green[columns].tolist(),
        colour_map.distance_mm[columns].tolist(),
        distance[chosen].astype(np.float64).tolist(),
        strict=True,
    )
    return [ObstacleLine(*values) for values in rows_of]


def group_lines(
    lines: list[ObstacleLine], image_shape: tuple[int, int], options: FusionOptions
) -> tuple[ObstacleGroup, ...]:
    """Group lines of neighbouring strips into objects and place each group's label.

    Two neighbouring lines belong to the same object when their laser distances differ by
    less than ``object_threshold_mm``; a strip without a line separates objects. The label is
    the group's nearest laser distance, at the end of its middle line.
    """
    height, width = image_shape
    groups: list[ObstacleGroup] = []
    run: list[ObstacleLine] = []
    for line in lines:
        if run and (
            line.strip != run[-1].strip + 1
            or abs(line.laser_mm - run[-1].laser_mm) >= options.object_threshold_mm
        ):
            groups.append(_group(run, height, width))
            run = []
        run.append(line)
    if run:
        groups.append(_group(run, height, width))
    return tuple(groups)


def distance_label(distance_mm: float) -> str:
    """The label text of a distance: whole millimetres."""
    return f"{int(np.floor(distance_mm + 0.5))} mm"


def _group(run: list[ObstacleLine], height: int, width: int) -> ObstacleGroup:
    distance = float(min(line.laser_mm for line in run))
    label = distance_label(distance)
    (text_w, text_h), _ = cv2.getTextSize(label, LABEL_FONT, LABEL_SCALE, 1)
    end = run[len(run) // 2]
    x = min(max(end.column - text_w // 2, 0), max(width - text_w, 0))
    y = min(max(end.row - LABEL_GAP_PX, text_h), height - 1)
    return ObstacleGroup(tuple(run), distance, label, (x, y))


def line_pixels(
    lines: list[ObstacleLine], height: int, width: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Rasterise every line from the robot's centre: rows, columns and the line index.

    A line of ``n = max(|dx|, |dy|)`` steps has the points ``t = 0..n`` at
    ``centre + round(t * (dx, dy) / n)`` (half up): ``floor((2 d t + n) / 2n)``. The
    division is done in float64, where it is exact: numerator and denominator are whole
    numbers far below 2**53, and a quotient that is not whole lies at least ``1 / 2n`` from
    the next whole number, far beyond the rounding of one division.
    """
    x0, y0 = robot_centre(height, width)
    if not lines:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    ends = np.array([(line.column, line.row) for line in lines], dtype=np.int64)
    dx = ends[:, 0] - x0
    dy = ends[:, 1] - y0
    steps = np.maximum(np.abs(dx), np.abs(dy))
    counts = steps + 1
    which = np.repeat(np.arange(len(lines), dtype=np.int64), counts)
    starts = (np.cumsum(counts) - counts).astype(np.float64)
    t = np.arange(int(counts.sum()), dtype=np.float64) - np.repeat(starts, counts)
    twice_n = np.repeat(2.0 * np.maximum(steps, 1), counts)
    half = twice_n * 0.5
    cols = np.floor((np.repeat(2.0 * dx, counts) * t + half) / twice_n).astype(np.int64) + x0
    rows = np.floor((np.repeat(2.0 * dy, counts) * t + half) / twice_n).astype(np.int64) + y0
    return rows, cols, which


def _paint_lines(out: Image, lines: list[ObstacleLine]) -> None:
    height, width = out.shape[:2]
    rows, cols, which = line_pixels(lines, height, width)
    if which.size == 0:
        return
    count = len(lines)
    reds = np.array([line.red for line in lines], dtype=np.int64)
    greens = np.array([line.green for line in lines], dtype=np.uint8)
    # Where lines cross, the reddest wins, then the later strip: rank the lines so, key each
    # point by pixel then rank (int32 where it fits), sort, and keep each pixel's last key.
    by_priority = np.argsort(reds * count + np.arange(count, dtype=np.int64))
    rank = np.empty(count, dtype=np.int64)
    rank[by_priority] = np.arange(count, dtype=np.int64)
    bits = max(count - 1, 1).bit_length()
    key_type = np.int32 if (height * width) << bits < 2**31 else np.int64
    key = ((rows * width + cols).astype(key_type) << bits) | rank[which].astype(key_type)
    key.sort()
    pixel = key >> bits
    last = np.flatnonzero(np.append(pixel[1:] != pixel[:-1], True))
    winner = by_priority[key[last] & ((1 << bits) - 1)]
    flat = out.reshape(-1, 3)
    target = pixel[last]
    flat[target, 0] = 0
    flat[target, 1] = greens[winner]
    flat[target, 2] = reds[winner].astype(np.uint8)


def _write_labels(out: Image, groups: tuple[ObstacleGroup, ...]) -> None:
    """Black outline, the colour of the group's nearest line inside."""
    for group in groups:
        nearest = max(group.lines, key=lambda line: line.red)
        colour = (0, nearest.green, nearest.red)
        for ink, thickness in (((0, 0, 0), 3), (colour, 1)):
            cv2.putText(
                out,
                group.label,
                group.label_origin,
                LABEL_FONT,
                LABEL_SCALE,
                ink,
                thickness,
                cv2.LINE_AA,
            )


def fuse_eye(
    eye: Image, laser_scan: Any, options: FusionOptions, edges: Image | None = None
) -> FusedEye:
    """Fuse a laser scan onto one camera image.

    Parameters
    ----------
    eye : (H, W, 3) uint8 BGR
        One camera image; not modified.
    laser_scan : (181,) int
        Laser samples in mm, index = bearing (0 = robot's right); 8183..8191 no return.
    options : FusionOptions
        The thesis's parameters; ``options.mode`` chooses colours, lines or both.
    edges : (H, W) uint8, optional
        A precomputed edge image; by default Canny and dilation with ``options``.

    Returns
    -------
    FusedEye
        The augmented (H, W, 3) uint8 image, the edges, the colour map and the groups.
    """
    check_image(eye, "eye")
    samples = laser_array(laser_scan)
    height, width = eye.shape[:2]
    top = min(max(options.map_top_px, 0), height)
    if edges is None:
        edges = fusion_edges(eye, options)
    else:
        check_image(edges, "edges", channels=None)
        if edges.shape != (height, width):
            raise ValueError(f"edges has shape {edges.shape}, expected {(height, width)}")
    colour_map = laser_colour_map(samples, width, options)
    base_row, found = obstacle_bases(edges, top)
    image = np.array(eye, copy=True, order="C")
    if options.mode.colors:
        mask = _coloured_rows(edges, base_row, colour_map.valid, top, options.surface_height_px)
        _add_to_rows(image, top, mask, added_colours(colour_map, options.alpha))
    lines = obstacle_lines(base_row, found, colour_map, options)
    groups = group_lines(lines, (height, width), options)
    if options.mode.lines:
        _paint_lines(image, lines)
        _write_labels(image, groups)
    return FusedEye(image, edges, colour_map, groups)
