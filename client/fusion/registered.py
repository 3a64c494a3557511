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
from client.fusion.edges import Image, check_image, detect_edges
from client.fusion.options import FusionOptions
from client.fusion.overlay import (
    FusedEye,
    ObstacleGroup,
    ObstacleLine,
    group_lines,
    robot_centre,
)
from protocol.camera import EyeSide, StereoHeadModel
from protocol.headers import AHEAD_BEARING, BEYOND_MAX, LASER_SAMPLES, NO_RETURN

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
ARROW_ROW_SHARE = 0.7
"""The out-of-view arrow's row, as a share of the image height from the top."""
LINE_THICKNESS_PX = 1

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
    ``weight`` the nearness weight (0 where not coloured).
    """

    bearing: npt.NDArray[np.int64]
    distance_mm: npt.NDArray[np.int64]
    coloured: npt.NDArray[np.bool_]
    top: npt.NDArray[np.int64]
    bottom: npt.NDArray[np.int64]
    red: npt.NDArray[np.uint8]
    green: npt.NDArray[np.uint8]
    weight: npt.NDArray[np.float32]

    def mask(self, height: int) -> npt.NDArray[np.bool_]:
        """The band pixels, (height, W) bool."""
        rows = np.arange(height, dtype=np.int64)[:, None]
        inside: npt.NDArray[np.bool_] = (rows >= self.top) & (rows <= self.bottom)
        return inside

    def colour_map(self) -> LaserColourMap:
        """The bands as the thesis's per-column colour map (strip = bearing order)."""
        shown = self.bearing >= 0
        strip = np.where(shown, self.bearing.max(initial=0) - self.bearing, -1)
        return LaserColourMap(
            strip, self.bearing, self.distance_mm, self.coloured, self.red, self.green
        )


def column_bearings(view: BearingView, eye: EyeGeometry) -> npt.NDArray[np.int64]:
    """Which bearing each image column shows: the one projected nearest to it, (W,) int64.

    -1 where the nearest projected bearing is more than one bearing's width away.
    """
    placed = np.flatnonzero(np.isfinite(view.column))
    columns = np.arange(eye.width, dtype=np.float64)
    if placed.size == 0:
        return np.full(eye.width, -1, dtype=np.int64)
    order = placed[np.argsort(view.column[placed], kind="stable")]
    sorted_columns = view.column[order]
    after = np.clip(np.searchsorted(sorted_columns, columns), 0, order.size - 1)
    before = np.clip(after - 1, 0, order.size - 1)
    nearer_before = np.abs(columns - sorted_columns[before]) <= np.abs(
        sorted_columns[after] - columns
    )
    nearest = np.where(nearer_before, before, after)
    width_px = eye.fx * math.radians(1.0)
    bearing = order[nearest].astype(np.int64)
    bearing[np.abs(sorted_columns[nearest] - columns) > width_px] = -1
    return bearing


def obstacle_bands(view: BearingView, eye: EyeGeometry, options: FusionOptions) -> ObstacleBands:
    """The per-column obstacle bands of a scan (see :class:`ObstacleBands`)."""
    bearing = column_bearings(view, eye)
    shown = bearing >= 0
    index = np.where(shown, bearing, 0)
    distance = np.where(shown, view.samples[index], NO_RETURN)
    coloured = shown & view.returned[index] & (distance <= options.max_laser_dist_mm)
    depth = np.where(coloured, view.depth_mm[index], np.inf)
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
        distance.astype(np.int64),
        coloured,
        top.astype(np.int64),
        bottom.astype(np.int64),
        red,
        green,
        weight.astype(np.float32),
    )


def colour_bands(
    eye_image: Image, bands: ObstacleBands, options: FusionOptions, edges: Image | None = None
) -> tuple[Image, Image]:
    """Blend each band's colour into the image: edges opaque, surface with alpha.

    Both are scaled by the band's nearness weight. Only the rows that hold a band are
    touched. Returns the new (H, W, 3) image and the (H, W) edge image used (zero outside
    the rows searched).
    """
    height, width = eye_image.shape[:2]
    out = np.array(eye_image, copy=True, order="C")
    searched = np.zeros((height, width), dtype=np.uint8)
    if not bands.coloured.any():
        return out, searched
    first = int(bands.top[bands.coloured & (bands.top <= bands.bottom)].min(initial=height))
    last = int(bands.bottom.max()) + 1
    if first >= last:
        return out, searched
    rows = slice(first, last)
    if edges is None:
        start = max(0, first - options.canny_blur_px)
        found = detect_edges(
            eye_image[start:last],
            options.canny_low_threshold,
            options.canny_high_threshold,
            options.canny_aperture,
            options.edge_dilation,
            blur=options.canny_blur_px,
        )
        searched[rows] = found[first - start :]
    else:
        searched = edges
    inside = (np.arange(first, last)[:, None] >= bands.top) & (
        np.arange(first, last)[:, None] <= bands.bottom
    )
    surface = (bands.weight * options.surface_alpha).astype(np.float32)
    alpha = np.where(searched[rows] != 0, bands.weight, surface)
    alpha = np.where(inside, alpha, np.float32(0.0)).astype(np.float32)
    layer = np.zeros((last - first, width, 3), dtype=np.uint8)
    layer[..., 1] = bands.green
    layer[..., 2] = bands.red
    blended = cv2.blendLinear(out[rows], layer, 1.0 - alpha, alpha)
    out[rows] = blended
    return out, searched


def registered_lines(
    view: BearingView, eye: EyeGeometry, options: FusionOptions
) -> tuple[list[ObstacleLine], list[tuple[tuple[int, int], tuple[int, int]] | None]]:
    """One line per bearing in view within ``max_line_dist_mm``, left to right.

    Each runs from the robot's centre, the bottom middle of the image as in the thesis, to
    its return's floor contact; the second list gives each line's end points, ``None`` when
    the contact is below the image (the obstacle is nearer than the floor the eye sees).
    """
    samples = view.samples
    chosen = np.flatnonzero(
        view.in_view & view.returned & (samples <= options.max_line_dist_mm)
    )[::-1]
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
    for k, bearing in enumerate(chosen.tolist()):
        lines.append(
            ObstacleLine(
                strip=leftmost - bearing,
                bearing=bearing,
                column=round(float(end_u[k])),
                row=round(float(end_v[k])),
                red=int(red[k]),
                green=int(green[k]),
                laser_mm=int(samples[bearing]),
                distance_mm=float(distance[k]),
            )
        )
        end = (lines[-1].column, lines[-1].row)
        segments.append((centre, end) if end[1] < eye.height else None)
    return lines, segments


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


def out_of_view(
    view: BearingView, eye: EyeGeometry, options: FusionOptions
) -> OutOfView | None:
    """The nearest return outside the eye's view within ``max_laser_dist_mm``, if any."""
    hidden = np.flatnonzero(
        view.returned & ~view.in_view & (view.samples <= options.max_laser_dist_mm)
    )
    if hidden.size == 0:
        return None
    bearing = int(hidden[np.argmin(view.samples[hidden])])
    left = bearing > AHEAD_BEARING or (
        bearing == AHEAD_BEARING and eye.left_mm < 0
    )
    row = int(eye.height * ARROW_ROW_SHARE)
    tip = (1, row) if left else (eye.width - 2, row)
    laser_mm = int(view.samples[bearing])
    return OutOfView(bearing, laser_mm, left, f"{laser_mm} mm", tip)


def draw_out_of_view(out: Image, hidden: OutOfView, options: FusionOptions) -> None:
    """The arrow at the image's edge pointing at the hidden return, and its distance."""
    red = int(distance_to_red(hidden.laser_mm, options.min_laser_dist_mm,
                              options.max_laser_dist_mm))
    colour = (0, int(red_to_green(red, options.laser_disparity)), red)
    x, y = hidden.tip
    tail = x + ARROW_LENGTH_PX if hidden.left else x - ARROW_LENGTH_PX
    cv2.arrowedLine(out, (tail, y), (x, y), (0, 0, 0), 6, cv2.LINE_AA, tipLength=0.4)
    cv2.arrowedLine(out, (tail, y), (x, y), colour, 3, cv2.LINE_AA, tipLength=0.4)
    box_w, box_h, baseline = _label_box(hidden.label)
    label_x = tail + 4 if hidden.left else tail - 4 - box_w
    origin = (label_x + LABEL_PAD_PX, y + box_h // 2 - LABEL_PAD_PX - baseline)
    draw_label(out, hidden.label, origin, colour)


def fuse_registered_eye(
    eye_image: Image, laser_scan: Any, options: FusionOptions, eye: EyeGeometry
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
    if options.mode.colors:
        image, edges = colour_bands(eye_image, bands, options)
    else:
        image = np.array(eye_image, copy=True, order="C")
        edges = np.zeros((height, width), np.uint8)
    lines, segments = registered_lines(view, eye, options)
    groups = place_labels(group_lines(lines, (height, width), options), bands, height, width)
    hidden = out_of_view(view, eye, options)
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
