"""Whether the view the operator sees is live: a pure judgement of the frame's age and the link.

``live`` only while frames keep arriving: the newest frame was received less than about three
frame periods ago (:data:`LIVE_PERIODS`, plus :data:`LIVE_SLACK_S` for a busy machine), and
the frame shown (fused from one of them) is at most :data:`SHOWN_LIMIT_S` old. ``stale`` when
the robot answers but no new frame came, the view fell behind, or the frame shown comes from
before a restart. ``offline`` when the robot does not answer. The console sends no move
unless live.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

LIVE_PERIODS = 3.0
"""A frame is current for this many frame periods after it was received."""
LIVE_SLACK_S = 0.15
"""Added to those periods: the scheduling of a loaded machine."""
SHOWN_LIMIT_S = 1.0
"""The frame shown may lag the newest received this much (its fusion) and still be live."""
OFFLINE_AFTER_S = 3.0
"""Nothing heard from the robot for this long (no frame, no heartbeat): offline."""


class ViewState(enum.StrEnum):
    """The page's ``data-field="state"``."""

    LIVE = "live"
    STALE = "stale"
    OFFLINE = "offline"


@dataclass(frozen=True, slots=True)
class Liveness:
    """The state, the shown frame's age (ms, ``None`` without a frame) and why, in words."""

    state: ViewState
    frame_age_ms: float | None
    reason: str

    @property
    def live(self) -> bool:
        """Whether the view is current (moves may be sent)."""
        return self.state is ViewState.LIVE


@dataclass(frozen=True, slots=True)
class LinkClock:
    """What the judgement needs, in one ``time.monotonic()`` clock (seconds)."""

    now: float
    shown_received_at: float | None
    """When the reply of the frame shown was received; ``None``: no frame yet."""
    newest_received_at: float | None
    """When the newest camera frame was received (shown or not yet)."""
    shown_is_current_robot: bool
    """False when the frame shown came from the robot before a restart or a new URL."""
    heard_at: float | None
    """When the robot last answered anything; ``None``: never."""
    unreachable: str | None
    """Why the last request failed to reach the robot; ``None`` when it answered."""
    frame_period_s: float


def live_limit_s(frame_period_s: float) -> float:
    """The longest time without a new frame that is still live."""
    return LIVE_PERIODS * frame_period_s + LIVE_SLACK_S


def judge(clock: LinkClock) -> Liveness:
    """``live``, ``stale`` or ``offline``, with the frame's age and the reason in words."""
    age_ms = (
        None
        if clock.shown_received_at is None
        else max(0.0, (clock.now - clock.shown_received_at) * 1000.0)
    )
    if clock.unreachable is not None:
        reason = f"the robot does not answer: {clock.unreachable}"
        return Liveness(ViewState.OFFLINE, age_ms, reason)
    if clock.heard_at is None:
        return Liveness(ViewState.OFFLINE, age_ms, "no answer from the robot yet")
    silent_s = clock.now - clock.heard_at
    if silent_s > OFFLINE_AFTER_S:
        return Liveness(ViewState.OFFLINE, age_ms, f"no answer from the robot for {silent_s:.1f} s")
    shown_at = clock.shown_received_at
    if age_ms is None or shown_at is None:
        return Liveness(ViewState.STALE, None, "no frame from the robot yet")
    if not clock.shown_is_current_robot:
        return Liveness(
            ViewState.STALE, age_ms, "the frame shown is from before the robot restarted"
        )
    quiet_s = clock.now - max(shown_at, clock.newest_received_at or shown_at)
    if quiet_s > live_limit_s(clock.frame_period_s):
        return Liveness(ViewState.STALE, age_ms, f"no new frame for {quiet_s:.1f} s")
    if age_ms > SHOWN_LIMIT_S * 1000.0:
        reason = f"the view is {age_ms / 1000.0:.1f} s old (the fusion is behind)"
        return Liveness(ViewState.STALE, age_ms, reason)
    return Liveness(ViewState.LIVE, age_ms, "live")
