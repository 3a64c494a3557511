"""A slow, obvious, per-pixel reference of the thesis's fusion algorithm (4.4-4.5).

Written from the algorithm's description, not from ``client.fusion``: the tests and the
benchmark hold the vectorised implementation to it exactly. Only the edge image (OpenCV's
Canny, as in the thesis) and the label text rendering (``cv2.putText``) are OpenCV's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import cv2
import numpy as np

NO_RETURN_CODES = range(8183, 8192)
FONT = cv2.FONT_HERSHEY_SIMPLEX
SCALE = 0.4


@dataclass
class RefLine:
    strip: int
    bearing: int
    column: int
    row: int
    red: int
    green: int
    laser_mm: int
    distance_mm: float


@dataclass
class RefGroup:
    lines: list[RefLine]
    distance_mm: float
    label: str
    origin: tuple[int, int]


def reference_edges(eye: np.ndarray, o: Any) -> np.ndarray:
    grey = cv2.cvtColor(eye, cv2.COLOR_BGR2GRAY)
    if o.canny_blur_px > 1:
        grey = cv2.GaussianBlur(grey, (o.canny_blur_px, o.canny_blur_px), 0)
    edges = cv2.Canny(
        grey, o.canny_low_threshold, o.canny_high_threshold, apertureSize=o.canny_aperture
    )
    if o.edge_dilation:
        edges = cv2.dilate(edges, np.ones((3, 3), np.uint8), iterations=o.edge_dilation)
    return edges


def reference_colour(distance: int, o: Any) -> tuple[bool, int, int]:
    """(valid, RED, GREEN) of one laser sample, figure 4.7, exact fractions."""
    if distance in NO_RETURN_CODES:
        return False, 0, 0
    low, high = o.min_laser_dist_mm, o.max_laser_dist_mm
    clipped = min(max(distance, low), high)
    red = math.floor(Fraction(255 * (high - clipped), high - low) + Fraction(1, 2))
    green = math.floor(255.0 - red / o.laser_disparity + 0.5)
    green = min(max(green, 0), 255)
    return True, red, green


def reference_fuse(
    eye: np.ndarray, laser: list[int], o: Any, edges: np.ndarray | None = None
) -> tuple[np.ndarray, list[RefGroup]]:
    """The augmented eye and its groups, one pixel at a time."""
    if edges is None:
        edges = reference_edges(eye, o)
    height, width = edges.shape
    strips = o.laser_left_deg + o.laser_right_deg + 1
    top = o.map_top_px

    # 4.4: the colour map is an image as large as the camera's; every pixel takes the colour
    # of its strip, and strip k from the image's left edge is bearing 90 + Lft - k.
    colour_map = [[(0, 0, False, 0, 0)] * width for _ in range(height)]
    for y in range(height):
        for x in range(width):
            k = x * strips // width
            bearing = 90 + o.laser_left_deg - k
            valid, red, green = reference_colour(int(laser[bearing]), o)
            colour_map[y][x] = (k, bearing, valid, red, green)

    # 4.5: scan the edge image from the bottom; the first white pixel met in a column is the
    # base of the obstacle that column sees.
    base = [-1] * width
    for y in range(height - 1, top - 1, -1):
        for x in range(width):
            if edges[y, x] and base[x] < 0:
                base[x] = y

    out = eye.copy()
    if o.mode != "lines":
        for y in range(height):
            for x in range(width):
                _, _, valid, red, green = colour_map[y][x]
                if not valid or y < top:
                    continue
                on_edge = edges[y, x] != 0
                on_surface = base[x] >= 0 and base[x] - o.surface_height_px < y <= base[x]
                if on_edge or on_surface:
                    add_red = math.floor(red * o.alpha + 0.5)
                    add_green = math.floor(green * o.alpha + 0.5)
                    out[y, x, 2] = min(255, int(out[y, x, 2]) + add_red)
                    out[y, x, 1] = min(255, int(out[y, x, 1]) + add_green)

    # One line per strip, to the lowest base of its columns (leftmost on a tie).
    lines: list[RefLine] = []
    for k in range(strips):
        best = None
        for x in range(width):
            strip, _, valid, _, _ = colour_map[height - 1][x]
            if strip != k or not valid or base[x] < 0:
                continue
            if best is None or base[x] > base[best]:
                best = x
        if best is None:
            continue
        _, bearing, _, red, green = colour_map[base[best]][best]
        # The distance the colour stands for (the thesis's inverse formula); the line, the
        # grouping and the label go by the laser's own distance, which the scale only caps.
        distance = o.max_laser_dist_mm - red * (o.max_laser_dist_mm - o.min_laser_dist_mm) / 255.0
        if int(laser[bearing]) > o.max_line_dist_mm:
            continue
        lines.append(
            RefLine(k, bearing, best, base[best], red, green, int(laser[bearing]), distance)
        )

    # Objects: neighbouring strips closer than the threshold.
    groups: list[RefGroup] = []
    current: list[RefLine] = []
    for line in lines:
        if current and (
            line.strip != current[-1].strip + 1
            or abs(line.laser_mm - current[-1].laser_mm) >= o.object_threshold_mm
        ):
            groups.append(_ref_group(current, height, width))
            current = []
        current.append(line)
    if current:
        groups.append(_ref_group(current, height, width))

    if o.mode != "colors":
        cx, cy = width // 2, height - 1
        winner = [[-1] * width for _ in range(height)]
        colour = {}
        for line in lines:
            key = line.red * strips + line.strip
            colour[key] = (0, line.green, line.red)
            dx, dy = line.column - cx, line.row - cy
            n = max(abs(dx), abs(dy))
            for t in range(n + 1):
                if n == 0:
                    px, py = cx, cy
                else:
                    px = cx + math.floor(Fraction(dx * t, n) + Fraction(1, 2))
                    py = cy + math.floor(Fraction(dy * t, n) + Fraction(1, 2))
                winner[py][px] = max(winner[py][px], key)
        for y in range(height):
            for x in range(width):
                if winner[y][x] >= 0:
                    out[y, x] = colour[winner[y][x]]
        for group in groups:
            nearest = group.lines[0]
            for line in group.lines:
                if line.red > nearest.red:
                    nearest = line
            cv2.putText(out, group.label, group.origin, FONT, SCALE, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(
                out,
                group.label,
                group.origin,
                FONT,
                SCALE,
                (0, nearest.green, nearest.red),
                1,
                cv2.LINE_AA,
            )
    return out, groups


def _ref_group(lines: list[RefLine], height: int, width: int) -> RefGroup:
    distance = min(line.laser_mm for line in lines)
    label = f"{distance} mm"
    (tw, th), _ = cv2.getTextSize(label, FONT, SCALE, 1)
    end = lines[len(lines) // 2]
    x = min(max(end.column - tw // 2, 0), max(width - tw, 0))
    y = min(max(end.row - 4, th), height - 1)
    return RefGroup(list(lines), distance, label, (x, y))
