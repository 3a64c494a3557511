"""What the pages are told besides the frame: the view's state, the link, the last move.

One JSON-ready document per change (``/api/state``'s ``status`` and each WebSocket message),
built from the session's pieces; every number in it is finite.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from client.teleguide.session import RobotSession


def page_status(session: RobotSession) -> dict[str, Any]:
    """The session's state for the pages."""
    state = session.state
    fusion = session.config.fusion
    now = time.monotonic()
    view = session.liveness()
    problems = [f"robot unreachable: {state.unreachable}"] if state.unreachable else []
    problems += [state.problem] if state.problem else []
    problems += state.recent_failures(now)
    reachable = False if state.unreachable else (True if state.heard_at is not None else None)
    return {
        "state": view.state.value,
        "state_reason": view.reason,
        "frame_age_ms": None if view.frame_age_ms is None else round(view.frame_age_ms),
        "reachable": reachable,
        "problem": "; ".join(problems) or None,
        "robot": session.config.url,
        "motion": state.motion,
        "banner": state.banner,
        "last_move": state.last_move,
        "round_trip_ms": state.round_trip_ms,
        "fused_fps": round(session.fusion.fps.rate(), 1),
        "frame_rate_hz": state.frame_rate_hz,
        "move_rate_hz": state.move_rate_hz,
        "repeat_hz": round(session.repeat_hz, 2),
        "mode": fusion.mode.value,
        "registration": session.head.registration,
        "eye": fusion.eye.value,
        "recording": str(session.writer.out_dir) if session.writer is not None else None,
        "viewers": session.viewers,
        "counters": dict(state.counters),
    }
