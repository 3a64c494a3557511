"""What the console knows of its robot besides the frame: reachability, rates, the last move,
the robot's own settings, failures; and the change counter pages wait on.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from client.pacing import DEFAULT_MOVE_RATE_HZ
from client.teleguide.documents import RobotStatus, SafetyView
from client.teleguide.liveness import LinkClock, Liveness, judge
from client.teleguide.ordering import FrameStamp

logger = logging.getLogger(__name__)

DEFAULT_FRAME_RATE_HZ = 30.0
COUNTERS = (
    "fused",
    "repeats",
    "late",
    "restarts",
    "dropped",
    "malformed",
    "moves",
    "refused",
    "rate_limited",
    "not_live",
    "fusion_failed",
    "document_failed",
    "recording_failed",
)
"""The console's counters, as ``/api/state`` shows them."""
Failure = Literal["fusion", "document", "recording"]
"""What can fail without stopping the console: each is counted (``<kind>_failed``)."""
SAFETY_FRESH_S = 1.0
"""A ``/safety.json`` older than this is no verdict for the move of now."""
PROBLEM_SHOWN_S = 10.0
"""A failure (a fusion that raised, a bad document) stays on the page this long."""


@dataclass(frozen=True, slots=True)
class Problem:
    """A failure worth showing: what, when (``time.monotonic()``), how many times so far."""

    text: str
    at: float
    count: int = 1


@dataclass
class SessionState:
    """The console's knowledge of the robot, read by the pages."""

    unreachable: str | None = None
    """Why the last request did not reach the robot; ``None`` once it answers."""
    heard_at: float | None = None
    """When the robot last answered anything (``time.monotonic()``)."""
    problem: str | None = None
    """The robot answered, but not with a frame (a 503 naming the sensor, ...)."""
    motion: str | None = None
    banner: str | None = None
    last_move: dict[str, Any] | None = None
    round_trip_ms: float | None = None
    frame_rate_hz: float = DEFAULT_FRAME_RATE_HZ
    robot_status: RobotStatus = field(default_factory=RobotStatus)
    safety: SafetyView | None = None
    safety_at: float | None = None
    safety_problem: str | None = None
    failures: dict[str, Problem] = field(default_factory=dict)
    """The latest failure of each kind (``fusion``, ``document``), shown for a while."""
    counters: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    notice: Callable[[str], None] = field(default=lambda text: logger.warning("%s", text))
    """Tells the operator's terminal that the robot went away or came back (once each)."""

    @property
    def move_rate_hz(self) -> float:
        """The robot's move rate, as its ``/status.json`` says (else the default)."""
        return self.robot_status.settings.move_rate or DEFAULT_MOVE_RATE_HZ

    @property
    def frame_period_s(self) -> float:
        """The robot's frame period as seen."""
        return 1.0 / self.frame_rate_hz

    def current_safety(self, now: float) -> SafetyView | None:
        """The robot's verdicts before the move, if read within :data:`SAFETY_FRESH_S`."""
        if self.safety_at is None or now - self.safety_at >= SAFETY_FRESH_S:
            return None
        return self.safety

    def heard(self, now: float | None = None) -> None:
        """The robot answered."""
        self.heard_at = time.monotonic() if now is None else now
        if self.unreachable is not None:
            self.notice("the robot answers again")
        self.unreachable = None

    def lost(self, problem: str) -> bool:
        """The robot did not answer (``problem``); True when it answered until now."""
        first = self.unreachable is None
        if first:
            self.notice(f"robot unreachable ({problem}); reconnecting")
        self.unreachable = problem
        return first

    def fail(self, kind: Failure, text: str, now: float | None = None) -> bool:
        """Record a failure of ``kind``; True the first time this text is seen (log it)."""
        now = time.monotonic() if now is None else now
        self.counters[f"{kind}_failed"] += 1
        previous = self.failures.get(kind)
        first = previous is None or previous.text != text
        count = 1 if previous is None else previous.count + 1
        self.failures[kind] = Problem(text, now, count)
        return first

    def recent_failures(self, now: float) -> list[str]:
        """The failures of the last :data:`PROBLEM_SHOWN_S`, in words."""
        return [
            f"{kind} failed ({problem.count}x): {problem.text}"
            for kind, problem in self.failures.items()
            if now - problem.at < PROBLEM_SHOWN_S
        ]


class ChangeSignal:
    """A version bumped on every change; pages wait for it to move."""

    def __init__(self) -> None:
        self.version = 0
        self.closing = False
        self._changed = asyncio.Condition()

    async def bump(self) -> None:
        """Something changed: wake every waiter."""
        self.version += 1
        async with self._changed:
            self._changed.notify_all()

    async def wait(self, seen: int, timeout: float) -> int:
        """Wait until the version passes ``seen`` (or ``timeout``); the version now."""
        async with self._changed:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(
                    self._changed.wait_for(lambda: self.version != seen or self.closing), timeout
                )
        return self.version


class Received(Protocol):
    """A frame as the view's judgement needs it (a fused frame or a fetched reply)."""

    @property
    def stamp(self) -> FrameStamp: ...

    @property
    def received_s(self) -> float: ...


def liveness(
    state: SessionState,
    shown: Received | None,
    newest: Received | None,
    epoch: int,
    now: float,
) -> Liveness:
    """The view's state now, from what ``state`` knows, the frame shown and the newest one
    received (``epoch``: the robot run of now)."""
    return judge(
        LinkClock(
            now=now,
            shown_received_at=shown.received_s if shown is not None else None,
            newest_received_at=newest.received_s if newest is not None else None,
            shown_is_current_robot=shown is not None and shown.stamp.epoch == epoch,
            heard_at=state.heard_at,
            unreachable=state.unreachable,
            frame_period_s=state.frame_period_s,
        )
    )
