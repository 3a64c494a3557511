"""One distance in operator words: the hull's clearance along the path, as the safety stop
measures it, and a direction as people say it ("12 degrees left", "ahead").

Pure geometry on the 181 laser samples (the laser at the robot's centre, as the stop takes
it): a return is *in the path* when it lies ahead of the centre within half the robot's width
plus the path margin of the centre line; its clearance is its distance from the round hull.
The laser range stays a secondary figure. The next step's footprint and the path beyond it
are given on the floor (mm) and in each eye's image (through the head's camera model).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from client.fusion.registered import EyeGeometry
from client.teleguide.documents import SafetyView, StatusSettings
from protocol.camera import EyeSide, StereoHeadModel
from protocol.headers import AHEAD_BEARING, BEARING_AHEAD, BEARING_LEFT, BEYOND_MAX, LASER_SAMPLES

FloatArray = npt.NDArray[np.float64]

ROBOT_WIDTH_MM = 500.0
"""The Morduc base's width (the simulator's), used when the robot's status does not say."""
PATH_MARGIN_MM = 100.0
STEP_MM = 100.0
STOP_MM = 300.0
"""The server's defaults for the path margin, the step and the stop distance."""
AHEAD_WITHIN_DEG = 2.5
"""A bearing this near straight ahead is said "ahead"."""
NEAR_STEPS = 2
"""The footprint turns amber ("near") this many steps before the stop refuses."""
PATH_SHOWN_MM = 4000.0
"""The path is drawn this far ahead of the hull when nothing stands in it."""


@dataclass(frozen=True, slots=True)
class Hull:
    """The robot's round hull and the stop's path, in mm."""

    radius_mm: float = ROBOT_WIDTH_MM / 2.0
    margin_mm: float = PATH_MARGIN_MM
    step_mm: float = STEP_MM
    stop_mm: float = STOP_MM

    @classmethod
    def of(cls, settings: StatusSettings) -> Hull:
        """The hull the robot's ``/status.json`` settings describe (defaults where silent)."""
        width = settings.robot_width_mm or ROBOT_WIDTH_MM
        return cls(
            radius_mm=width / 2.0,
            margin_mm=PATH_MARGIN_MM
            if settings.path_margin_mm is None
            else settings.path_margin_mm,
            step_mm=settings.step_mm or STEP_MM,
            stop_mm=STOP_MM if settings.safety_stop_mm is None else settings.safety_stop_mm,
        )

    @property
    def half_path_mm(self) -> float:
        """Half the path's width: half the robot's width plus the margin."""
        return self.radius_mm + self.margin_mm


def direction_words(bearing_deg: float) -> str:
    """A laser bearing (90 ahead, 0 right, 180 left) as people say it: "12° left"."""
    off = bearing_deg - AHEAD_BEARING
    if abs(off) <= AHEAD_WITHIN_DEG:
        return "ahead"
    return f"{round(abs(off))}° {'left' if off > 0 else 'right'}"


def _ranges(samples: Sequence[int]) -> FloatArray:
    """The samples as mm, NaN where there was no return."""
    values = np.asarray(samples, dtype=np.float64)
    if values.shape != (LASER_SAMPLES,):
        raise ValueError(f"a laser scan has {LASER_SAMPLES} samples, got shape {values.shape}")
    return np.where((values >= BEYOND_MAX) & (values <= 8191), np.nan, values)


@dataclass(frozen=True, slots=True)
class PathObstacle:
    """The return nearest the hull in the path: its clearance, bearing and laser range."""

    clearance_mm: float
    bearing_deg: int
    range_mm: float

    def words(self) -> str:
        """``640 mm, 12° left``."""
        return f"{round(self.clearance_mm)} mm, {direction_words(self.bearing_deg)}"


def hull_distances(samples: Sequence[int], hull: Hull) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Each bearing's distance from the hull (mm, NaN without a return) and whether the
    return lies in the path."""
    ranges = _ranges(samples)
    ahead, left = ranges * BEARING_AHEAD, ranges * BEARING_LEFT
    distance = np.maximum(0.0, ranges - hull.radius_mm)
    with np.errstate(invalid="ignore"):
        in_path = (ahead > 0) & (np.abs(left) <= hull.half_path_mm)
    return distance, in_path


def nearest_in_path(samples: Sequence[int], hull: Hull) -> PathObstacle | None:
    """The return nearest the hull along the path, ``None`` when the path is free."""
    distance, in_path = hull_distances(samples, hull)
    masked = np.where(in_path, distance, np.nan)
    if np.all(np.isnan(masked)):
        return None
    bearing = int(np.nanargmin(masked))
    return PathObstacle(float(masked[bearing]), bearing, float(_ranges(samples)[bearing]))


def obstacle_rows(
    groups: Sequence[dict[str, Any]], samples: Sequence[int], hull: Hull
) -> list[dict[str, Any]]:
    """The fusion's obstacle groups in operator words, nearest first, each obstacle once.

    Each row: ``clearance_mm`` (from the hull), ``bearing_deg`` and ``direction`` of the
    group's nearest return, ``laser_mm`` (its range), ``in_path``, ``text``. Groups of the two
    eyes that cover the same bearings are one obstacle.
    """
    distance, in_path = hull_distances(samples, hull)
    ranges = _ranges(samples)
    spans: list[tuple[int, int]] = []
    for group in groups:
        low, high = sorted(int(b) for b in group["bearings_deg"])
        for index, (seen_low, seen_high) in enumerate(spans):
            if low <= seen_high and seen_low <= high:  # the other eye's view of it
                spans[index] = (min(low, seen_low), max(high, seen_high))
                break
        else:
            spans.append((max(0, low), min(LASER_SAMPLES - 1, high)))
    rows = []
    for low, high in spans:
        window = distance[low : high + 1]
        if np.all(np.isnan(window)):
            continue
        bearing = low + int(np.nanargmin(window))
        clearance = float(distance[bearing])
        where = direction_words(bearing)
        path = bool(in_path[bearing])
        rows.append(
            {
                "clearance_mm": round(clearance),
                "bearing_deg": bearing,
                "direction": where,
                "laser_mm": round(float(ranges[bearing])),
                "in_path": path,
                "text": f"{round(clearance)} mm from the hull, {where}"
                + (" (in the path)" if path else ""),
            }
        )
    return sorted(rows, key=lambda row: row["clearance_mm"])


class Verdict(enum.StrEnum):
    """What a forward step would get now, as the footprint and the gauge colour it."""

    CLEAR = "clear"
    NEAR = "near"
    """Allowed, but within :data:`NEAR_STEPS` steps of the stop."""
    REFUSED = "refused"
    UNKNOWN = "unknown"
    """No verdict from the robot (no ``/safety.json``, or it is not current)."""


def forward_verdict(safety: SafetyView | None, hull: Hull) -> Verdict:
    """The colour of the next forward step from the robot's ``/safety.json``."""
    if safety is None:
        return Verdict.UNKNOWN
    if safety.moves.fow.strip().lower() != "ok":
        return Verdict.REFUSED
    clearance = safety.clearance_mm
    if clearance is not None and clearance < hull.stop_mm + NEAR_STEPS * hull.step_mm:
        return Verdict.NEAR
    return Verdict.CLEAR


def floor_shapes(hull: Hull, clearance_mm: float | None) -> dict[str, list[list[float]]]:
    """The next step's footprint and the path ahead on the floor, ``[ahead, left]`` mm.

    ``step``: the band the hull's front sweeps in one step; ``path``: the hull's width from
    its front to the nearest obstacle in the path (or :data:`PATH_SHOWN_MM`); ``stop``: the
    line the hull's front may not pass (the obstacle less the stop distance), when in reach.
    """
    r = hull.radius_mm
    reach = PATH_SHOWN_MM if clearance_mm is None else max(0.0, min(clearance_mm, PATH_SHOWN_MM))
    arc = np.linspace(-math.pi / 2, math.pi / 2, 13)
    front = np.stack([r * np.cos(arc), r * np.sin(arc)], axis=1)  # right to left
    step = np.concatenate([front + np.array([hull.step_mm, 0.0]), front[::-1]])
    path = [[r, -r], [r + reach, -r], [r + reach, r], [r, r]]
    shapes = {"step": np.round(step, 1).tolist(), "path": path}
    if clearance_mm is not None and clearance_mm - hull.stop_mm > 0:
        line = r + clearance_mm - hull.stop_mm
        shapes["stop"] = [[line, -r], [line, r]]
    return shapes


def image_shapes(
    shapes: dict[str, list[list[float]]], camera: StereoHeadModel, radius_mm: float
) -> dict[str, dict[str, list[list[float]]]]:
    """The floor shapes in each eye's image, as fractions of its width and height (the part
    the eye sees: a shape under the view is left out), and ``edge``: where the path enters
    the view at its bottom row (the next steps lie below it when the head looks level)."""
    eyes: dict[str, dict[str, list[list[float]]]] = {}
    for side in EyeSide:
        eye = EyeGeometry.of(camera, side)
        nearest = eye.forward_mm + eye.fy * eye.height_mm / max(1.0, eye.height - 1 - eye.cy)
        column, row, _ = eye.project([nearest, nearest], [-radius_mm, radius_mm], 0.0)
        drawn = {"edge": np.round(np.stack([column / eye.width, row / eye.height], 1), 4).tolist()}
        for name, points in shapes.items():
            clipped = _clip_beyond(np.asarray(points, np.float64), nearest, closed=name != "stop")
            if len(clipped) < 2:
                continue
            column, row, _ = eye.project(clipped[:, 0], clipped[:, 1], 0.0)
            uv = np.stack([column / eye.width, row / eye.height], axis=1)
            drawn[name] = np.round(uv, 4).tolist()
        eyes[side.value] = drawn
    return eyes


def _clip_beyond(points: FloatArray, ahead_mm: float, closed: bool) -> FloatArray:
    """The polygon (or line) ``points`` cut to ``ahead >= ahead_mm`` (Sutherland-Hodgman)."""
    out: list[FloatArray] = []
    count = len(points)
    pairs = range(count) if closed else range(count - 1)
    if not closed and count and points[0][0] >= ahead_mm:
        out.append(points[0])
    for index in pairs:
        a, b = points[index], points[(index + 1) % count]
        a_in, b_in = a[0] >= ahead_mm, b[0] >= ahead_mm
        if a_in != b_in:
            t = (ahead_mm - a[0]) / (b[0] - a[0])
            out.append(a + t * (b - a))
        if b_in:
            out.append(b)
    return np.asarray(out, np.float64).reshape(-1, 2)
