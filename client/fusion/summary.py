"""What one fused frame found, each obstacle listed once however many eyes show it.

Every eye is fused from the same laser scan, so an obstacle two eyes show is the same bearings
and the same laser distances in both. The frame's list merges the eyes' lines by bearing and
groups them as one eye's are grouped (:func:`~client.fusion.overlay.group_lines`): with one
eye shown it is that eye's groups; with two, each obstacle once, naming the eyes that show it.
The returns out of view are listed once too, and not at all where another eye shown sees them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from client.fusion.options import FusionOptions
from client.fusion.overlay import FusedEye, ObstacleLine, group_lines
from client.fusion.registered import OutOfView
from protocol.camera import EyeSide


@dataclass(frozen=True, slots=True)
class FrameObstacle:
    """One obstacle of the frame: its bearings from its left end to its right end, how many
    bearings have a line to it, its nearest laser distance (mm) and label, the eyes showing it."""

    bearings: tuple[int, int]
    lines: int
    distance_mm: float
    label: str
    eyes: tuple[EyeSide, ...]

    def to_dict(self) -> dict[str, Any]:
        """Its entry in a frame's record (``frames.jsonl``'s ``obstacles``)."""
        return {
            "eyes": [side.value for side in self.eyes],
            "bearings_deg": list(self.bearings),
            "lines": self.lines,
            "distance_mm": round(self.distance_mm, 1),
            "laser_min_mm": round(self.distance_mm),
            "label": self.label,
        }


@dataclass(frozen=True, slots=True)
class HiddenReturn:
    """A nearest return out of view, drawn as an arrow in ``eyes``."""

    hidden: OutOfView
    eyes: tuple[EyeSide, ...]

    def to_dict(self) -> dict[str, Any]:
        """Its entry in a frame's record (``frames.jsonl``'s ``out_of_view``)."""
        return {"eyes": [side.value for side in self.eyes], **self.hidden.to_dict()}


Shown = Sequence[tuple[EyeSide, FusedEye]]


def _bearings(fused: FusedEye) -> set[int]:
    return {line.bearing for group in fused.groups for line in group.lines}


def frame_obstacles(shown: Shown, options: FusionOptions) -> tuple[FrameObstacle, ...]:
    """The obstacles of the eyes shown, each once, from the image's left edge to its right."""
    by_bearing: dict[int, ObstacleLine] = {}
    for _, fused in shown:
        for group in fused.groups:
            for line in group.lines:
                by_bearing.setdefault(line.bearing, line)
    if not by_bearing:
        return ()
    leftmost = max(by_bearing)
    lines = [
        replace(by_bearing[bearing], strip=leftmost - bearing)
        for bearing in sorted(by_bearing, reverse=True)
    ]
    seen = [(side, _bearings(fused)) for side, fused in shown]
    obstacles = []
    for group in group_lines(lines, shown[0][1].image.shape[:2], options):
        bearings = {line.bearing for line in group.lines}
        obstacles.append(
            FrameObstacle(
                bearings=group.bearings,
                lines=len(group.lines),
                distance_mm=group.distance_mm,
                label=group.label,
                eyes=tuple(side for side, has in seen if has & bearings),
            )
        )
    return tuple(obstacles)


def frame_out_of_view(
    shown: Shown, obstacles: tuple[FrameObstacle, ...]
) -> tuple[HiddenReturn, ...]:
    """The eyes' out-of-view returns, each bearing once, less those an obstacle of the frame
    holds (another eye shown sees them)."""
    spans = [(min(o.bearings), max(o.bearings)) for o in obstacles]
    hidden: dict[int, tuple[OutOfView, list[EyeSide]]] = {}
    for side, fused in shown:
        arrow = fused.out_of_view
        if arrow is None or any(low <= arrow.bearing <= high for low, high in spans):
            continue
        hidden.setdefault(arrow.bearing, (arrow, []))[1].append(side)
    return tuple(HiddenReturn(arrow, tuple(sides)) for arrow, sides in hidden.values())
