"""What the page shows beside the view: one frame's telemetry, the motion banner, the fps.

Pure functions of a reply and its fused frame, so they are tested without a server. The
distances are the operator's (:mod:`client.teleguide.clearance`): the hull's clearance
first, with its direction; the laser range second.
"""

from __future__ import annotations

import collections
import math
import re
import time
from typing import Any

from client.fusion import FusionOptions
from client.pipeline import AugmentedFrame
from client.teleguide.clearance import Hull, direction_words, nearest_in_path, obstacle_rows
from protocol.errors import ProtocolError
from protocol.headers import AHEAD_BEARING
from protocol.names import LASER_AGE_HEADER, LASER_STALE_HEADER
from protocol.reply import MorducReply

_VERDICT = re.compile(
    r"(?P<verdict>refused|blocked)"
    r"(?:\s+(?P<reason>[a-z][a-z ]*?))?(?:\s+(?P<mm>\d+(?:\.\d+)?))?\s*$"
)
VERDICT_WORDS = {
    ("refused", "obstacle"): "refused: obstacle {mm} mm from the hull{where}",
    ("refused", "bumper"): "refused: a bumper is pressed on that side",
    ("refused", "laser stale"): "refused: the laser scan is too old to trust",
    ("refused", "laser missing"): "refused: there is no laser scan",
    ("refused", "laser unknown"): "refused: the laser cannot measure part of the path{where}",
    ("refused", "laser too near"): "refused: something is too near for the stereo laser{where}",
    ("refused", "unseen"): "refused: no sensor has seen part of the path yet",
    ("blocked", ""): "blocked: the robot moved {mm} mm of its step{where}",
}
"""Each verdict of the robot (``X-Morduc-Motion``) in the operator's words: ``{mm}`` is the
robot's number, ``{where}`` the direction of the nearest return in the path."""
MAX_LASER_AGE_MS = 1.0e9
"""A larger ``X-Laser-Age-Ms`` than this (over eleven days) is not an age."""


def motion_banner(motion: str | None, where: str | None = None) -> str | None:
    """The banner for an ``X-Morduc-Motion`` value (``None`` for a made move, ``ok``);
    ``where`` is the direction of the return that refused it ("12° left"), when known."""
    if motion is None or motion.strip().lower() == "ok":
        return None
    text = motion.strip()
    match = _VERDICT.match(text.lower())
    if match is None:
        return text
    key = (match["verdict"], match["reason"] or "")
    template = VERDICT_WORDS.get(key)
    mm = match["mm"]
    if template is None or ("{mm}" in template and mm is None):
        return text
    return template.format(mm=mm, where=f", {where}" if where else "")


def refusal_banner(reply: MorducReply, motion: str, hull: Hull) -> str | None:
    """The banner for a move's reply: its verdict, placed by the reply's own laser."""
    where = None
    try:
        laser = reply.laser
    except ProtocolError:
        laser = None
    if laser is not None:
        nearest = nearest_in_path(laser.samples, hull)
        if nearest is not None:
            where = direction_words(nearest.bearing_deg)
    return motion_banner(motion, where)


def laser_age_ms(reply: MorducReply) -> float | None:
    """The reply's ``X-Laser-Age-Ms``: ``None`` when absent, not a number, not finite or out
    of range (``nan``, ``inf``, ``-3``): the page shows it as unknown."""
    text = reply.header(LASER_AGE_HEADER)
    if text is None or len(text) > 32:
        return None
    try:
        age = float(text)
    except ValueError:
        return None
    return age if math.isfinite(age) and 0.0 <= age <= MAX_LASER_AGE_MS else None


def field_of_view(options: FusionOptions) -> tuple[int, int]:
    """The laser bearings at the image's left and right edges (the camera's view)."""
    return options.leftmost_bearing, AHEAD_BEARING - options.laser_right_deg


def frame_telemetry(
    reply: MorducReply, frame: AugmentedFrame, options: FusionOptions, hull: Hull
) -> dict[str, Any]:
    """The telemetry of one fused reply: pose, TickCount, bumpers, laser, obstacles.

    ``obstacles`` are the fusion's groups as the record has them; ``rows`` the same
    obstacles in the operator's words (each once, nearest the hull first); ``clearance`` the
    hull's clearance along the path by this frame's laser (``None``: the path is free).
    """
    record = frame.record
    try:
        laser = reply.laser
    except ProtocolError:
        laser = None
    samples = list(laser.samples) if laser is not None else None
    nearest = nearest_in_path(samples, hull) if samples is not None else None
    return {
        "resource": record["resource"],
        "odometry": record["odometry"],
        "laser": samples,
        "laser_age_ms": laser_age_ms(reply),
        "laser_stale": reply.header(LASER_STALE_HEADER) is not None,
        "obstacles": record["obstacles"],
        "rows": obstacle_rows(record["obstacles"], samples, hull) if samples is not None else [],
        "clearance": None
        if nearest is None
        else {
            "clearance_mm": round(nearest.clearance_mm),
            "bearing_deg": nearest.bearing_deg,
            "direction": direction_words(nearest.bearing_deg),
            "laser_mm": round(nearest.range_mm),
        },
        "fov_bearings": list(field_of_view(options)),
        "mode": options.mode.value,
        "eye": options.eye.value,
        "size": record["size"],
        "timings": record["timings"],
    }


class RateMeter:
    """Events per second over the last ``window_s`` seconds."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._times: collections.deque[float] = collections.deque()

    def tick(self, now: float | None = None) -> None:
        """One more event."""
        now = time.monotonic() if now is None else now
        self._times.append(now)
        self._forget(now)

    def rate(self, now: float | None = None) -> float:
        """Events per second lately."""
        now = time.monotonic() if now is None else now
        self._forget(now)
        if len(self._times) < 2:
            return 0.0
        span = max(now - self._times[0], self._times[-1] - self._times[0])
        return (len(self._times) - 1) / span if span > 0 else 0.0

    def _forget(self, now: float) -> None:
        while self._times and now - self._times[0] > self.window_s:
            self._times.popleft()
