"""What the pages are told besides the frame: the view's state, the link, the last move.

One JSON-ready document per change (``/api/state``'s ``status`` and each WebSocket message),
built from the session's pieces; every number in it is finite.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import time
from typing import TYPE_CHECKING, Any

from client.teleguide.clearance import (
    NEAR_STEPS,
    Hull,
    Verdict,
    direction_words,
    floor_shapes,
    forward_verdict,
    image_shapes,
)
from client.teleguide.state import SessionState
from client.teleguide.telemetry import motion_banner
from protocol.camera import StereoHeadModel

if TYPE_CHECKING:
    from client.teleguide.session import RobotSession

logger = logging.getLogger(__name__)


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
        "viewers": session.consumers.pages,
        "counters": dict(state.counters),
        "options_version": session.options_version,
        **safety_part(state, session.hull(), session.head.model, now),
    }


def safety_part(
    state: SessionState, hull: Hull, camera: StereoHeadModel | None, now: float
) -> dict[str, Any]:
    """The verdict before the move (``safety``) and the next step's footprint to draw."""
    view = state.current_safety(now)
    verdict = forward_verdict(view, hull)
    clearance = view.clearance_mm if view is not None else None
    nearest = view.nearest if view is not None else None
    where = direction_words(nearest.bearing_deg) if nearest is not None else None
    near_mm = hull.stop_mm + NEAR_STEPS * hull.step_mm
    if view is None:
        problem = state.safety_problem or "no verdict from the robot yet"
        words = f"no verdict before the move: {problem}"
    elif verdict is Verdict.REFUSED:
        words = motion_banner(view.moves.fow, where) or view.moves.fow
    elif clearance is None:
        words = "clear: nothing in the path"
    else:
        words = f"{verdict.value}: {round(clearance)} mm along the path" + (
            f", {where}" if where else ""
        )
    rounded = None if clearance is None else round(clearance, -1)
    return {
        "safety": {
            "verdict": verdict.value,
            "text": words,
            "moves": view.moves.model_dump() if view is not None else None,
            "clearance_mm": None if clearance is None else round(clearance),
            "direction": where,
            "laser_mm": None if nearest is None else round(nearest.range_mm),
            "source": None if nearest is None else nearest.source,
            "stop_mm": hull.stop_mm,
            "near_mm": near_mm,
            "step_mm": hull.step_mm,
        },
        "footprint": {"verdict": verdict.value, **_footprint(hull, rounded, camera)},
    }


@functools.lru_cache(maxsize=64)
def _footprint(
    hull: Hull, clearance_mm: float | None, camera: StereoHeadModel | None
) -> dict[str, Any]:
    """The next step and the path on the floor (mm) and, with a camera model, in each eye."""
    floor = floor_shapes(hull, clearance_mm)
    eyes = image_shapes(floor, camera, hull.radius_mm) if camera is not None else None
    return {"floor": floor, "eyes": eyes}


def page_json(body: object) -> str:
    """``body`` as strict JSON for a page: a non-finite number (from a hostile robot, past
    every check) becomes ``null`` and is logged, never a failed answer."""
    try:
        return json.dumps(body, allow_nan=False)
    except ValueError:
        logger.warning("a non-finite number in a page's document: sent as null")
        return json.dumps(_finite(body), allow_nan=False)


def _finite(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(item) for item in value]
    return value
