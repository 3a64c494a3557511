"""The registered fusion: the laser laid on the image through the head's camera model.

Each laser return is a point of the laser plane; the eye's pinhole model puts it at an image
column (no equal strips), and the flat floor under it gives the row where the obstacle meets
the floor. The obstacle's band runs from ``floor_margin_mm`` above that contact up to
``band_height_mm``; only the band is coloured, the edges inside it opaque and its surface
with ``surface_alpha``, both weighed by nearness. Lines run on the floor from the robot's
centre to each floor contact; each object group gets one label inside the frame; the nearest
return the eye cannot see becomes an arrow at the image's edge. The colours are the thesis's
(:mod:`client.fusion.colormap`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from client.fusion.colormap import (
    LaserColourMap,
    distance_to_red,
    laser_array,
    red_to_distance,
    red_to_green,
)
from client.fusion.edges import edge_margin, edges_in_rows
from client.fusion.options import FusionOptions
from client.fusion.overlay import (
    FusedEye,
    ObstacleGroup,
    ObstacleLine,
    group_lines,
    lowest_rows,
    robot_centre,
    rows_between,
)
from protocol.camera import EyeSide, StereoHeadModel
from protocol.headers import AHEAD_BEARING, BEYOND_MAX, LASER_SAMPLES, NO_RETURN
from protocol.image import Image, check_image

FloatArray = npt.NDArray[np.float64]

MIN_DEPTH_MM = 50.0
"""Points nearer the eye's plane than this are not projected."""
FAR_MM = 1.0e6
"""Where a bearing without a return is placed: only its direction counts."""
NEAR_WEIGHT_FLOOR = 0.35
"""The colour weight of an obstacle at ``max_laser_dist_mm``; 1 at ``min_laser_dist_mm``."""
LABEL_FONT = cv2.FONT_HERSHEY_SIMPLEX
LABEL_SCALE = 0.5
LABEL_PAD_PX = 3
LABEL_TRIES = 6
ARROW_LENGTH_PX = 48
ARROW_ROW_SHARES = (0.7, 0.6, 0.8, 0.5, 0.9, 0.4, 0.3)
"""Rows tried for the out-of-view arrow, as shares of the image height from the top: the
first whose label is clear of the groups' labels."""
LINE_THICKNESS_PX = 1
STEREO_WINDOW_PX = 7
STEREO_MISMATCH = 14
"""Mean grey difference between the eyes above which a pixel is not at the band's depth."""
STEREO_RUN_PX = 5

_BEARING_RAD = np.radians(np.arange(LASER_SAMPLES, dtype=np.float64) - AHEAD_BEARING)


@dataclass(frozen=True, slots=True)
class EyeGeometry:
    """One eye registered to the laser: its pinhole model and where its optical centre is.

    ``forward_mm`` ahead of the laser's centre, ``left_mm`` left of the laser's axis,
    ``height_mm`` above the floor.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    forward_mm: float
    left_mm: float
    height_mm: float

    @classmethod
    def of(cls, model: StereoHeadModel, side: EyeSide) -> EyeGeometry:
        """The geometry of one eye of ``model``."""
        eye = model.eye(side)
        return cls(
            width=eye.width,
            height=eye.height,
            fx=eye.fx,
            fy=eye.fy,
            cx=eye.cx,
            cy=eye.cy,
            forward_mm=model.head_forward_mm,
            left_mm=model.eye_left_mm(side),
            height_mm=model.head_height_mm,
        )

    def project(
        self, ahead_mm: npt.ArrayLike, left_mm: npt.ArrayLike, up_mm: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Pixel ``(column, row)`` and depth of points given from the laser's foot (mm).

        Column and row are NaN where the point is less than ``MIN_DEPTH_MM`` ahead of the eye.
        """
        depth = np.asarray(ahead_mm, dtype=np.float64) - self.forward_mm
        ahead = depth > MIN_DEPTH_MM
        safe = np.where(ahead, depth, np.nan)
        column = self.cx + self.fx * (self.left_mm - np.asarray(left_mm, np.float64)) / safe
        row = self.cy + self.fy * (self.height_mm - np.asarray(up_mm, np.float64)) / safe
        return column, row, depth

    def floor_row(self, depth_mm: npt.ArrayLike, up_mm: float = 0.0) -> FloatArray:
        """The image row of a point ``up_mm`` above the floor at ``depth_mm`` from the eye."""
        row: FloatArray = self.cy + self.fy * (self.height_mm - up_mm) / np.asarray(
            depth_mm, np.float64
        )
        return row


@dataclass(frozen=True, slots=True)
class BearingView:
    """Where the eye sees each of the 181 laser bearings (arrays of shape (181,)).

    ``column`` and ``depth_mm`` of the return (of the direction far away when there was
    none; ``column`` NaN behind the eye), ``returned`` whether the laser measured a distance,
    ``in_view`` whether the column lies inside the image.
    """

    samples: npt.NDArray[np.int64]
    column: FloatArray
    depth_mm: FloatArray
    returned: npt.NDArray[np.bool_]
    in_view: npt.NDArray[np.bool_]


def bearing_view(laser_scan: Any, eye: EyeGeometry) -> BearingView:
    """Project each bearing's return through the eye's pinhole model.

    Parameters
    ----------
    laser_scan : (181,) int
        Laser samples in mm, index = bearing (0 = the robot's right); 8183..8191 no return.
    eye : EyeGeometry
    """
    samples = laser_array(laser_scan)
    returned = (samples < BEYOND_MAX) | (samples > NO_RETURN)
    reach = np.where(returned, samples, FAR_MM).astype(np.float64)
    column, _, depth = eye.project(
        reach * np.cos(_BEARING_RAD), reach * np.sin(_BEARING_RAD), eye.height_mm
    )
    with np.errstate(invalid="ignore"):
        in_view = (column >= -0.5) & (column < eye.width - 0.5)
    return BearingView(samples, column, depth, returned, in_view)


@dataclass(frozen=True, slots=True)
class ObstacleBands:
    """Per image column (arrays of shape (W,)): the bearing it shows and its obstacle's band.

    ``bearing`` -1 where no bearing lies within a bearing's width; ``coloured`` where the
    bearing returned within ``max_laser_dist_mm``; rows ``top``..``bottom`` (inclusive, from
    ``map_top_px``) are the band, empty where ``top > bottom``; ``red``/``green`` the colour,
    ``weight`` the nearness weight (0 where not coloured); ``depth_mm`` the return's depth
    from the eye (``inf`` where not coloured).
    """

    bearing: npt.NDArray[np.int64]
    distance_mm: npt.NDArray[np.int64]
    depth_mm: FloatArray
    coloured: npt.NDArray[np.bool_]
    top: npt.NDArray[np.int64]
    bottom: npt.NDArray[np.int64]
    red: npt.NDArray[np.uint8]
    green: npt.NDArray[np.uint8]
    weight: npt.NDArray[np.float32]

    def pixels(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Row and column of every band pixel, column by column (each band top to bottom)."""
        columns = np.flatnonzero(self.top <= self.bottom)
        counts = self.bottom[columns] - self.top[columns] + 1
        starts = np.cumsum(counts) - counts
        offset = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(starts, counts)
        return np.repeat(self.top[columns], counts) + offset, np.repeat(columns, counts)

    def mask(self, height: int) -> npt.NDArray[np.bool_]:
        """The band pixels, (height, W) bool."""
        return rows_between(slice(0, height), self.top, self.bottom)

    def colour_map(self) -> LaserColourMap:
        """The bands as the thesis's per-column colour map (strip = bearing order)."""
        shown = self.bearing >= 0
        strip = np.where(shown, self.bearing.max(initial=0) - self.bearing, -1)
        return LaserColourMap(
            strip, self.bearing, self.distance_mm, self.coloured, self.red, self.green
        )


@dataclass(frozen=True, slots=True)
class ColumnSamples:
    """What each image column shows of the scan (arrays of shape (W,)).

    ``bearing`` the bearing projected nearest (-1 where none lies within a bearing's
    width), ``returned`` whether it measured a distance; ``distance_mm`` and ``depth_mm``
    interpolated between the two bearings either side where both lie on one object (their
    ranges differ by less than ``object_threshold_mm``), else the nearest bearing's.
    """

    bearing: npt.NDArray[np.int64]
    returned: npt.NDArray[np.bool_]
    distance_mm: FloatArray
    depth_mm: FloatArray


def column_samples(view: BearingView, eye: EyeGeometry, options: FusionOptions) -> ColumnSamples:
    """Map the projected bearings onto the image columns (see :class:`ColumnSamples`)."""
    width = eye.width
    placed = np.flatnonzero(np.isfinite(view.column))
    if placed.size == 0:
        none = np.full(width, -1, dtype=np.int64)
        far = np.full(width, np.inf)
        return ColumnSamples(none, np.zeros(width, bool), far, far)
    columns = np.arange(width, dtype=np.float64)
    order = placed[np.argsort(view.column[placed], kind="stable")]
    sorted_columns = view.column[order]
    after = np.clip(np.searchsorted(sorted_columns, columns), 0, order.size - 1)
    before = np.clip(after - 1, 0, order.size - 1)
    at_before, at_after = sorted_columns[before], sorted_columns[after]
    nearest = np.where(np.abs(columns - at_before) <= np.abs(at_after - columns), before, after)
    bearing = order[nearest].astype(np.int64)
    bearing[np.abs(sorted_columns[nearest] - columns) > eye.fx * math.radians(1.0)] = -1
    returned = view.returned[np.maximum(bearing, 0)] & (bearing >= 0)
    b, a = order[before], order[after]
    span = at_after - at_before
    share = np.clip(np.divide(columns - at_before, span, out=np.zeros(width), where=span > 0), 0, 1)
    samples = view.samples.astype(np.float64)
    one_object = (
        view.returned[b]
        & view.returned[a]
        & (np.abs(samples[b] - samples[a]) < options.object_threshold_mm)
    )
    near = np.maximum(bearing, 0)
    distance = np.where(one_object, (1 - share) * samples[b] + share * samples[a], samples[near])
    inverse = (1 - share) / view.depth_mm[b] + share / view.depth_mm[a]
    depth = np.where(one_object, 1.0 / np.maximum(inverse, 1e-12), view.depth_mm[near])
    return ColumnSamples(bearing, returned, distance, depth)


def obstacle_bands(view: BearingView, eye: EyeGeometry, options: FusionOptions) -> ObstacleBands:
    """The per-column obstacle bands of a scan (see :class:`ObstacleBands`)."""
    seen = column_samples(view, eye, options)
    bearing = seen.bearing
    distance = np.where(seen.returned, np.round(seen.distance_mm), NO_RETURN).astype(np.int64)
    coloured = seen.returned & (distance <= options.max_laser_dist_mm)
    depth = np.where(coloured, seen.depth_mm, np.inf)
    top = np.ceil(eye.floor_row(depth, options.band_height_mm))
    bottom = np.floor(eye.floor_row(depth, options.floor_margin_mm))
    top = np.maximum(np.nan_to_num(top, nan=0.0), options.map_top_px)
    bottom = np.minimum(np.nan_to_num(bottom, nan=-1.0, posinf=-1.0), eye.height - 1)
    bottom[~coloured] = -1
    red = distance_to_red(distance, options.min_laser_dist_mm, options.max_laser_dist_mm)
    green = red_to_green(red, options.laser_disparity)
    red[~coloured] = 0
    green[~coloured] = 0
    weight = NEAR_WEIGHT_FLOOR + (1.0 - NEAR_WEIGHT_FLOOR) * red.astype(np.float32) / 255.0
    weight[~coloured] = 0.0
    return ObstacleBands(
        bearing,
        distance,
        depth,
        coloured,
        top.astype(np.int64),
        bottom.astype(np.int64),
        red,
        green,
        weight.astype(np.float32),
    )


def stereo_trim(
    bands: ObstacleBands,
    eye_image: Image,
    other_image: Image,
    eye: EyeGeometry,
    *,
    other_cx: float,
    baseline_mm: float,
    eye_grey: Image | None = None,
) -> ObstacleBands:
    """Lower each band's top to where the other eye stops seeing the obstacle's depth.

    A band runs up to ``band_height_mm``, but the obstacle may end lower, with something
    farther behind it. The other eye sees a pixel at the obstacle's depth shifted by the
    disparity ``fx * baseline / depth``; where the two eyes disagree (the mean grey
    difference over a ``STEREO_WINDOW_PX`` window above ``STEREO_MISMATCH`` for
    ``STEREO_RUN_PX`` rows, both eyes compared at half resolution), the pixel lies at another
    depth, and the band stops below the lowest such run. ``other_cx`` is the other eye's
    principal point; the other eye is the right one when ``eye.left_mm > 0``. ``eye_grey``
    is this eye in grey over the rows compared (:func:`band_grey`), converted here otherwise.
    """
    height, width = eye_image.shape[:2]
    live = bands.coloured & (bands.top <= bands.bottom)
    if not live.any() or width < 2:
        return bands
    # Compared at half resolution (2x2 means): a quarter of the work, the same decisions.
    pad = STEREO_WINDOW_PX
    first = max(0, int(bands.top[live].min()) - pad) // 2 * 2
    last = min(height, int(bands.bottom[live].max()) + 1 + pad)
    last = first + (last - first) // 2 * 2
    if last <= first:
        return bands
    toward = 1.0 if eye.left_mm > 0 else -1.0  # the right eye sees a point further left
    disparity = np.where(live, eye.fx * baseline_mm / np.where(live, bands.depth_mm, 1.0), 0.0)
    columns = np.arange(width, dtype=np.float64) + (other_cx - eye.cx) - toward * disparity
    half_w, half_h = width // 2, (last - first) // 2
    half_columns = (columns[0 : 2 * half_w : 2] + columns[1 : 2 * half_w : 2]) / 4.0 - 0.25
    map_x = np.ascontiguousarray(np.broadcast_to(half_columns.astype(np.float32), (half_h, half_w)))
    map_y = np.ascontiguousarray(
        np.broadcast_to(np.arange(half_h, dtype=np.float32)[:, None], (half_h, half_w))
    )
    size = (half_w, half_h)
    if eye_grey is None:
        grey_rows = cv2.cvtColor(eye_image[first:last, : 2 * half_w], cv2.COLOR_BGR2GRAY)
    else:
        grey_rows = eye_grey[first:last, : 2 * half_w]
    grey = cv2.resize(grey_rows, size, interpolation=cv2.INTER_AREA)
    other_grey = cv2.resize(
        cv2.cvtColor(other_image[first:last], cv2.COLOR_BGR2GRAY),
        (width // 2, half_h),
        interpolation=cv2.INTER_AREA,
    )
    seen = cv2.remap(other_grey, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    window = max(2, STEREO_WINDOW_PX // 2)
    mismatch = cv2.blur(cv2.absdiff(grey, seen), (window, window))
    seen_by_both = (half_columns >= 0) & (half_columns <= half_w - 1)  # else it cannot tell
    half_elsewhere = cv2.erode(
        ((mismatch > STEREO_MISMATCH) & seen_by_both).astype(np.uint8),
        np.ones((max(1, STEREO_RUN_PX // 2), 1), np.uint8),
    )
    # The lowest full row inside each column's band whose half row disagrees, found on the
    # half rows: half row h holds rows first + 2h and first + 2h + 1, so it meets the band
    # top..bottom where (top - first) // 2 <= h <= (bottom - first) // 2.
    elsewhere = rows_between(
        slice(0, half_h), (bands.top - first) // 2, (bands.bottom - first) // 2
    )
    elsewhere[:, : 2 * half_w] &= (
        cv2.resize(half_elsewhere, (2 * half_w, half_h), interpolation=cv2.INTER_NEAREST) != 0
    )
    elsewhere[:, 2 * half_w :] = False
    half_row = lowest_rows(elsewhere)
    lowest = np.minimum(first + 2 * half_row + 1, bands.bottom)
    top = np.where(half_row >= 0, np.maximum(bands.top, lowest + 1), bands.top)
    return replace(bands, top=top.astype(np.int64))


def band_grey(eye_image: Image, bands: ObstacleBands, options: FusionOptions) -> Image:
    """The eye in grey over its bands' rows and the margins the stereo trim and the edges read
    around them, zero elsewhere: converted once for both."""
    height = eye_image.shape[0]
    rows = band_rows(bands, height)
    grey = np.zeros(eye_image.shape[:2], dtype=np.uint8)
    if rows.stop > rows.start:
        margin = max(STEREO_WINDOW_PX + 1, edge_margin(options))
        first, last = max(0, rows.start - margin), min(height, rows.stop + margin)
        grey[first:last] = cv2.cvtColor(eye_image[first:last], cv2.COLOR_BGR2GRAY)
    return grey


def band_rows(bands: ObstacleBands, height: int) -> slice:
    """The rows that hold any band (an empty slice when none)."""
    live = bands.coloured & (bands.top <= bands.bottom)
    if not live.any():
        return slice(0, 0)
    return slice(int(bands.top[live].min()), min(int(bands.bottom[live].max()) + 1, height))


def colour_bands(
    eye_image: Image,
    bands: ObstacleBands,
    options: FusionOptions,
    edges: Image | None = None,
    *,
    eye_grey: Image | None = None,
) -> tuple[Image, Image]:
    """Blend each band's colour into the image: edges opaque, surface with alpha.

    Both are scaled by the band's nearness weight; only band pixels are touched. The edges
    are the thesis's (Canny and dilation with ``options``), searched in the band rows only
    unless ``edges`` is given (from ``eye_grey``, :func:`band_grey`, where given). Returns the
    new (H, W, 3) image and the (H, W) edge image used (zero outside the rows searched).
    """
    height, width = eye_image.shape[:2]
    out = np.array(eye_image, copy=True, order="C")
    rows = band_rows(bands, height)
    if edges is None:
        edges = edges_in_rows(eye_image if eye_grey is None else eye_grey, rows, options)
    if rows.stop <= rows.start:
        return out, edges
    pixel_rows, pixel_columns = bands.pixels()
    flat = pixel_rows * width + pixel_columns
    weight = bands.weight[pixel_columns]
    surface = weight * np.float32(options.surface_alpha)
    alpha = np.where(np.take(edges.reshape(-1), flat) != 0, weight, surface)[None]
    colour = np.zeros((width, 3), dtype=np.uint8)
    colour[:, 1] = bands.green
    colour[:, 2] = bands.red
    # Only the band pixels, gathered into one row, blended and put back (a pixel as 3 bytes)
    pixels = out.reshape(-1, 3)
    seen = np.take(pixels, flat, axis=0)[None]
    blended = cv2.blendLinear(
        seen, np.take(colour, pixel_columns, axis=0)[None], 1.0 - alpha, alpha
    )
    as_pixels = np.dtype((np.void, 3))
    np.put(pixels.reshape(-1).view(as_pixels), flat, blended.reshape(-1).view(as_pixels))
    return out, edges


def registered_lines(
    view: BearingView, eye: EyeGeometry, options: FusionOptions
) -> tuple[list[ObstacleLine], list[tuple[tuple[int, int], tuple[int, int]] | None]]:
    """One line per bearing in view within ``max_line_dist_mm``, left to right.

    Each runs from the robot's centre, the bottom middle of the image as in the thesis, to
    its return's floor contact; the second list gives each line's end points, ``None`` when
    the contact is below the image (the obstacle is nearer than the floor the eye sees).
    """
    samples = view.samples
    chosen = np.flatnonzero(view.in_view & view.returned & (samples <= options.max_line_dist_mm))[
        ::-1
    ]
    if chosen.size == 0:
        return [], []
    red = distance_to_red(samples[chosen], options.min_laser_dist_mm, options.max_laser_dist_mm)
    green = red_to_green(red, options.laser_disparity)
    distance = red_to_distance(red, options.min_laser_dist_mm, options.max_laser_dist_mm)
    ahead = samples[chosen] * np.cos(_BEARING_RAD[chosen])
    left = samples[chosen] * np.sin(_BEARING_RAD[chosen])
    end_u, end_v, _ = eye.project(ahead, left, 0.0)
    centre = robot_centre(eye.height, eye.width)
    leftmost = int(chosen[0])
    lines: list[ObstacleLine] = []
    segments: list[tuple[tuple[int, int], tuple[int, int]] | None] = []
    # one conversion per array, not per line (rint is round's half-to-even)
    columns = np.rint(end_u).astype(np.int64).tolist()
    rows = np.rint(end_v).astype(np.int64).tolist()
    rows_of = zip(
        chosen.tolist(),
        columns,
        rows,
        red.tolist(),
        green.tolist(),
        samples[chosen].tolist(),
        distance.tolist(),
        strict=True,
    )
    for bearing, column, row, line_red, line_green, laser_mm, distance_mm in rows_of:
        lines.append(
            ObstacleLine(
                strip=leftmost - bearing,
                bearing=bearing,
                column=column,
                row=row,
                red=line_red,
                green=line_green,
                laser_mm=laser_mm,
                distance_mm=distance_mm,
            )
        )
        segments.append((centre, (column, row)) if row < eye.height else None)
    return lines, segments


@functools.lru_cache(maxsize=1024)
def _label_box(label: str) -> tuple[int, int, int]:
    (text_w, text_h), baseline = cv2.getTextSize(label, LABEL_FONT, LABEL_SCALE, 1)
    return text_w + 2 * LABEL_PAD_PX, text_h + baseline + 2 * LABEL_PAD_PX, baseline


def _overlaps(box: tuple[int, int, int, int], placed: list[tuple[int, int, int, int]]) -> bool:
    x, y, w, h = box
    return any(
        x < px + pw and px < x + w and y < py + ph and py < y + h for px, py, pw, ph in placed
    )


def place_labels(
    groups: tuple[ObstacleGroup, ...], bands: ObstacleBands, height: int, width: int
) -> tuple[ObstacleGroup, ...]:
    """Put each group's label above its band, wholly inside the frame, clear of the others.

    ``label_origin`` is the text's bottom-left corner; the box around it adds
    ``LABEL_PAD_PX``. Nearer groups are placed first; a label that would overlap one
    already placed moves up (then down) by its own height.
    """
    placed: list[tuple[int, int, int, int]] = []
    moved: dict[int, ObstacleGroup] = {}
    for index in sorted(range(len(groups)), key=lambda i: groups[i].distance_mm):
        group = groups[index]
        box_w, box_h, baseline = _label_box(group.label)
        columns = [min(max(line.column, 0), width - 1) for line in group.lines]
        tops = [int(bands.top[c]) for c in columns if bands.coloured[c]]
        anchor_row = min(tops) if tops else height // 2
        middle = columns[len(columns) // 2]
        x = min(max(middle - box_w // 2, 0), max(width - box_w, 0))
        y0 = min(max(anchor_row - box_h - 2, 0), max(height - box_h, 0))
        y = y0
        for attempt in range(1, 2 * LABEL_TRIES + 1):
            if not _overlaps((x, y, box_w, box_h), placed):
                break
            step = (attempt + 1) // 2 * (box_h + 1)
            y = y0 - step if attempt % 2 else y0 + step
            y = min(max(y, 0), max(height - box_h, 0))
        placed.append((x, y, box_w, box_h))
        origin = (x + LABEL_PAD_PX, y + box_h - LABEL_PAD_PX - baseline)
        moved[index] = replace(group, label_origin=origin)
    return tuple(moved[i] for i in range(len(groups)))


def draw_label(
    out: Image, label: str, origin: tuple[int, int], colour: tuple[int, int, int]
) -> None:
    """White text on a black box framed in the obstacle's colour, drawn in place."""
    box_w, box_h, baseline = _label_box(label)
    x = origin[0] - LABEL_PAD_PX
    y = origin[1] + baseline + LABEL_PAD_PX - box_h
    cv2.rectangle(out, (x, y), (x + box_w - 1, y + box_h - 1), (0, 0, 0), cv2.FILLED)
    cv2.rectangle(out, (x, y), (x + box_w - 1, y + box_h - 1), colour, 1)
    cv2.putText(out, label, origin, LABEL_FONT, LABEL_SCALE, (255, 255, 255), 1, cv2.LINE_AA)


@dataclass(frozen=True, slots=True)
class OutOfView:
    """The nearest return the eye cannot see, drawn as an arrow at the image's edge."""

    bearing: int
    laser_mm: int
    left: bool
    """Whether it lies left of the image (else right)."""
    label: str
    tip: tuple[int, int]
    """The arrow's tip, (x, y) pixels, on the image's edge."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary."""
        return {
            "bearing_deg": self.bearing,
            "laser_mm": self.laser_mm,
            "side": "left" if self.left else "right",
            "label": self.label,
        }


def _group_boxes(groups: tuple[ObstacleGroup, ...]) -> list[tuple[int, int, int, int]]:
    boxes = []
    for group in groups:
        box_w, box_h, baseline = _label_box(group.label)
        x, y = group.label_origin
        boxes.append((x - LABEL_PAD_PX, y + baseline + LABEL_PAD_PX - box_h, box_w, box_h))
    return boxes


def _arrow_label_box(tip: tuple[int, int], left: bool, label: str) -> tuple[int, int, int, int]:
    box_w, box_h, _ = _label_box(label)
    x, y = tip
    tail = x + ARROW_LENGTH_PX if left else x - ARROW_LENGTH_PX
    label_x = tail + 4 if left else tail - 4 - box_w
    return label_x, y - box_h // 2, box_w, box_h


def out_of_view(
    view: BearingView,
    eye: EyeGeometry,
    options: FusionOptions,
    groups: tuple[ObstacleGroup, ...] = (),
    *,
    seen_elsewhere: npt.NDArray[np.bool_] | None = None,
) -> OutOfView | None:
    """The nearest return outside the eye's view within ``max_laser_dist_mm``, if any (and
    outside ``seen_elsewhere``, the (181,) bearings another eye shown sees).

    Its arrow goes on the first row of ``ARROW_ROW_SHARES`` whose label is clear of the
    ``groups``' labels.
    """
    outside = ~view.in_view if seen_elsewhere is None else ~(view.in_view | seen_elsewhere)
    hidden = np.flatnonzero(view.returned & outside & (view.samples <= options.max_laser_dist_mm))
    if hidden.size == 0:
        return None
    bearing = int(hidden[np.argmin(view.samples[hidden])])
    left = bearing > AHEAD_BEARING or (bearing == AHEAD_BEARING and eye.left_mm < 0)
    laser_mm = int(view.samples[bearing])
    label = f"{laser_mm} mm"
    taken = _group_boxes(groups)
    tips = [(1 if left else eye.width - 2, int(eye.height * share)) for share in ARROW_ROW_SHARES]
    clear = [tip for tip in tips if not _overlaps(_arrow_label_box(tip, left, label), taken)]
    return OutOfView(bearing, laser_mm, left, label, (clear or tips)[0])


def draw_out_of_view(out: Image, hidden: OutOfView, options: FusionOptions) -> None:
    """The arrow at the image's edge pointing at the hidden return, and its distance."""
    red = int(
        distance_to_red(hidden.laser_mm, options.min_laser_dist_mm, options.max_laser_dist_mm)
    )
    colour = (0, int(red_to_green(red, options.laser_disparity)), red)
    x, y = hidden.tip
    tail = x + ARROW_LENGTH_PX if hidden.left else x - ARROW_LENGTH_PX
    cv2.arrowedLine(out, (tail, y), (x, y), (0, 0, 0), 6, cv2.LINE_AA, tipLength=0.4)
    cv2.arrowedLine(out, (tail, y), (x, y), colour, 3, cv2.LINE_AA, tipLength=0.4)
    box_x, box_y, _, box_h = _arrow_label_box(hidden.tip, hidden.left, hidden.label)
    _, _, baseline = _label_box(hidden.label)
    origin = (box_x + LABEL_PAD_PX, box_y + box_h - LABEL_PAD_PX - baseline)
    draw_label(out, hidden.label, origin, colour)


@dataclass(frozen=True, slots=True)
class StereoPartner:
    """In a stereoscopic view, the other eye of the pair: a return it sees is not out of view
    (both eyes point at the same hidden return), and once it is fused (``lead``) this eye's
    labels and arrow follow its own (:func:`follow_labels`)."""

    eye: EyeGeometry
    lead: FusedEye | None = None


def _bearings(group: ObstacleGroup) -> set[int]:
    return {line.bearing for line in group.lines}


def follow_labels(
    groups: tuple[ObstacleGroup, ...],
    lead: tuple[ObstacleGroup, ...],
    lead_eye: EyeGeometry,
    laser_scan: Any,
    eye: EyeGeometry,
) -> tuple[ObstacleGroup, ...]:
    """Move each label to where the lead eye put its obstacle's label: the same rows, shifted
    only by the disparity of the lead's anchor bearing (its middle line), so that the two eyes'
    labels fuse at the obstacle's depth; kept wholly inside the frame.

    A group is its lead's when they share bearings (the most, if several); a group the lead
    eye does not show keeps its own place.
    """
    lead_columns = bearing_view(laser_scan, lead_eye).column
    own_columns = bearing_view(laser_scan, eye).column
    followed = []
    for group in groups:
        bearings = _bearings(group)
        shared, match = max(
            ((len(bearings & _bearings(g)), g) for g in lead),
            key=lambda pair: pair[0],
            default=(0, None),
        )
        if match is None or not shared:
            followed.append(group)
            continue
        anchor = match.lines[len(match.lines) // 2].bearing
        shift = lead_columns[anchor] - own_columns[anchor]
        if not math.isfinite(shift):
            followed.append(group)
            continue
        box_w, _, _ = _label_box(group.label)
        highest = max(eye.width - box_w, 0) + LABEL_PAD_PX
        x = min(max(match.label_origin[0] - round(shift), LABEL_PAD_PX), highest)
        followed.append(replace(group, label_origin=(x, match.label_origin[1])))
    return tuple(followed)


def fuse_registered_eye(
    eye_image: Image,
    laser_scan: Any,
    options: FusionOptions,
    eye: EyeGeometry,
    other: tuple[Image, float, float] | None = None,
    *,
    partner: StereoPartner | None = None,
) -> FusedEye:
    """Fuse a laser scan onto one camera image through the eye's camera model.

    Parameters
    ----------
    eye_image : (H, W, 3) uint8 BGR
        One camera image; not modified. Its size must be the model's.
    laser_scan : (181,) int
        Laser samples in mm, index = bearing (0 = robot's right); 8183..8191 no return.
    options : FusionOptions
        ``mode`` chooses colours, lines or both; ``band_height_mm``, ``floor_margin_mm``,
        ``surface_alpha``, the distances and the Canny options shape the result.
    eye : EyeGeometry
        The eye's intrinsics and mounting.
    other : (image, cx, baseline_mm), optional
        The other eye's image, its principal point column and the baseline: with it each
        band ends where the obstacle does (:func:`stereo_trim`); without, at
        ``band_height_mm``.
    partner : StereoPartner, optional
        In a stereoscopic view, the other eye: the arrow points at a return neither eye
        sees; once the other eye is fused, each label follows its (:func:`follow_labels`)
        and the arrow takes its row.

    Returns
    -------
    FusedEye
        The augmented image, the edges searched, the bands as a colour map, the groups
        (labels placed) and the out-of-view return.
    """
    check_image(eye_image, "eye")
    height, width = eye_image.shape[:2]
    if (width, height) != (eye.width, eye.height):
        raise ValueError(
            f"image is {width}x{height} but the camera model's eye is {eye.width}x{eye.height}"
        )
    view = bearing_view(laser_scan, eye)
    bands = obstacle_bands(view, eye, options)
    grey = band_grey(eye_image, bands, options)  # for the trim and the edges alike
    if other is not None:
        other_image, other_cx, baseline_mm = other
        check_image(other_image, "other eye")
        if other_image.shape != eye_image.shape:
            raise ValueError(
                f"the other eye has shape {other_image.shape}, this one {eye_image.shape}"
            )
        bands = stereo_trim(
            bands,
            eye_image,
            other_image,
            eye,
            other_cx=other_cx,
            baseline_mm=baseline_mm,
            eye_grey=grey,
        )
    if options.mode.colors:
        image, edges = colour_bands(eye_image, bands, options, eye_grey=grey)
    else:
        image = np.array(eye_image, copy=True, order="C")
        edges = np.zeros((height, width), np.uint8)
    lines, segments = registered_lines(view, eye, options)
    groups = place_labels(group_lines(lines, (height, width), options), bands, height, width)
    lead = partner.lead if partner is not None else None
    if partner is not None and lead is not None:
        groups = follow_labels(groups, lead.groups, partner.eye, laser_scan, eye)
    seen = bearing_view(laser_scan, partner.eye).in_view if partner is not None else None
    hidden = out_of_view(view, eye, options, groups, seen_elsewhere=seen)
    if hidden is not None and lead is not None and lead.out_of_view is not None:
        if lead.out_of_view.bearing == hidden.bearing:
            hidden = replace(hidden, tip=(hidden.tip[0], lead.out_of_view.tip[1]))
    if options.mode.lines:
        for line, segment in zip(lines, segments, strict=True):
            if segment is not None:
                colour = (0, line.green, line.red)
                cv2.line(image, segment[0], segment[1], colour, LINE_THICKNESS_PX, cv2.LINE_AA)
        for group in groups:
            nearest = max(group.lines, key=lambda line: line.red)
            draw_label(image, group.label, group.label_origin, (0, nearest.green, nearest.red))
        if hidden is not None:
            draw_out_of_view(image, hidden, options)
    return FusedEye(image, edges, bands.colour_map(), groups, hidden)
