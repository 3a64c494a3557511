"""What the page shows beside the view: one frame's telemetry, the motion banner, the fps.

Pure functions of a reply and its fused frame, so they are tested without a server.
"""

from __future__ import annotations

import collections
import math
import re
import time
from typing import Any

from client.fusion import FusionOptions
from client.pipeline import AugmentedFrame
from protocol.errors import ProtocolError
from protocol.headers import AHEAD_BEARING
from protocol.names import LASER_AGE_HEADER, LASER_STALE_HEADER
from protocol.reply import MorducReply

_REFUSAL = re.compile(r"refused\s+(?P<reason>[a-z][a-z ]*?)(?:\s+(?P<mm>\d+(?:\.\d+)?))?\s*$")
# What each refusal reason means for the operator ({mm}: the distance the server gave).
_REFUSAL_TEXT = {
    "obstacle": "refused: obstacle {mm} mm ahead",
    "bumper": "refused: a front bumper is pressed",
    "laser stale": "refused: the laser scan is stale",
}


def motion_banner(motion: str | None) -> str | None:
    """The banner for an ``X-Morduc-Motion`` value: ``None`` for a made move (``ok``)."""
    if motion is None or motion.strip().lower() == "ok":
        return None
    text = motion.strip()
    match = _REFUSAL.match(text.lower())
    if match is None:
        return text
    reason, mm = match["reason"], match["mm"]
    template = _REFUSAL_TEXT.get(reason)
    if template is None or ("{mm}" in template and mm is None):
        return f"refused: {reason}" + (f" {mm} mm" if mm else "")
    return template.format(mm=mm)


MAX_LASER_AGE_MS = 1.0e9
"""A larger ``X-Laser-Age-Ms`` than this (over eleven days) is not an age."""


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
    reply: MorducReply, frame: AugmentedFrame, options: FusionOptions
) -> dict[str, Any]:
    """The telemetry of one fused reply: pose, TickCount, bumpers, laser, obstacle groups."""
    record = frame.record
    try:
        laser = reply.laser
    except ProtocolError:
        laser = None
    return {
        "resource": record["resource"],
        "odometry": record["odometry"],
        "laser": list(laser.samples) if laser is not None else None,
        "laser_age_ms": laser_age_ms(reply),
        "laser_stale": reply.header(LASER_STALE_HEADER) is not None,
        "obstacles": record["obstacles"],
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
