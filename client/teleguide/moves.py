"""The console's moves: one at a time, within the robot's move rate, and never while blind.

A move is sent only while the view is live (:mod:`client.teleguide.liveness`): a stale or
offline view answers 409 with the reason and nothing reaches the robot. Moves are spaced a
little wider than the robot's ``--move-rate``; a robot's 429 blocks moves for its
``Retry-After``; a move that would wait longer than :data:`MAX_MOVE_WAIT_S` is refused rather
than queued. Every outcome is published on the session's verdict feed.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from client.pacing import retry_after_s, tick_count
from client.plan import FetchError
from client.teleguide.clearance import Hull
from client.teleguide.events import FetchedReply, MoveOutcome
from client.teleguide.feed import Feed
from client.teleguide.fetching import body_text, malformed, offline_words, unreachable
from client.teleguide.link import RobotLink
from client.teleguide.liveness import Liveness
from client.teleguide.ordering import FrameOrder
from client.teleguide.state import ChangeSignal, SessionState
from client.teleguide.telemetry import refusal_banner
from protocol.errors import ProtocolError
from protocol.names import MOTION_HEADER, ROBOT_HEADER
from protocol.resources import Extension, Move, Resource, Service

MOVE_RATE_MARGIN = 1.05
"""Moves are spaced a little wider than the robot's rate, so its bucket never runs dry."""
MAX_MOVE_WAIT_S = 1.0
"""A move that would wait longer than this for its turn is refused instead (never queued up)."""


ROBOT_REFUSALS: tuple[tuple[int, str, str], ...] = (
    (403, "needs the move token", "the robot wants its move token: give it under Network, token"),
    (403, "not allowed from", "the robot takes no moves from this console's address"),
    (429, "wrong move tokens", "the move token was wrong too often: the robot waits a while"),
    (429, "too many moves", "too many moves: the robot takes at most {rate:g} a second"),
)
"""The robot's refusals of a move (status, a phrase of its text) in the operator's words."""


def refusal_words(status: int, said: str, move_rate_hz: float) -> str:
    """The banner for a robot's refusal of a move (its text ``said`` when not known)."""
    for known_status, phrase, words in ROBOT_REFUSALS:
        if status == known_status and phrase in said:
            return "not moved: " + words.format(rate=move_rate_hz)
    return f"not moved: the robot answered {status}: {said}"


class MoveForwarder:
    """Forward the pages' moves to the robot, one at a time."""

    def __init__(
        self,
        state: SessionState,
        order: FrameOrder,
        signal: ChangeSignal,
        *,
        verdicts: Feed[MoveOutcome],
        liveness: Callable[[], Liveness],
        hull: Callable[[], Hull],
        take: Callable[[FetchedReply], None],
    ) -> None:
        self.state = state
        self.order = order
        self.signal = signal
        self.verdicts = verdicts
        self.liveness = liveness
        self.hull = hull
        self.take = take
        """Receives each move's reply (its frame shows the robot after the move)."""
        self._lock = asyncio.Lock()
        self._next_at = 0.0
        self._blocked_until = 0.0

    async def move(self, link: RobotLink | None, move: Move, cause: str | None) -> MoveOutcome:
        """Send ``move`` if the view is live and the robot's rate allows; the outcome."""
        async with self._lock:
            outcome = await self._gate(move, cause)
            if outcome is None:
                self._next_at = time.monotonic() + MOVE_RATE_MARGIN / self.state.move_rate_hz
                outcome = await self._forward(link, move, cause)
        self.verdicts.publish(outcome)
        return outcome

    async def _gate(self, move: Move, cause: str | None) -> MoveOutcome | None:
        """Why ``move`` is not sent now, or ``None`` (after waiting for its turn)."""
        blind = self._blind(move, cause)
        if blind is not None:
            return blind
        now = time.monotonic()
        if now < self._blocked_until:
            wait = self._blocked_until - now
            self.state.counters["rate_limited"] += 1
            text = f"the robot asked to wait {wait:.1f} s"
            return MoveOutcome(move, cause, 429, text, None, wait)
        wait = self._next_at - now
        if wait > MAX_MOVE_WAIT_S:
            text = "moves are coming faster than the robot takes them"
            return MoveOutcome(move, cause, 429, text, None, wait)
        if wait > 0:
            await asyncio.sleep(wait)
            return self._blind(move, cause)  # the view may have gone stale meanwhile
        return None

    def _blind(self, move: Move, cause: str | None) -> MoveOutcome | None:
        """The refusal of ``move`` while the view is not live, else ``None``."""
        view = self.liveness()
        if view.live:
            return None
        self.state.counters["not_live"] += 1
        text = f"not sent: {view.reason} ({view.state}); driving blind is refused"
        return MoveOutcome(move, cause, 409, text)

    async def _forward(self, link: RobotLink | None, move: Move, cause: str | None) -> MoveOutcome:
        state = self.state
        if link is None:
            return MoveOutcome(move, cause, 503, "the console is not connected to a robot")
        resource = Resource(Service.DATILASERANDIMG, move, Extension.JPG)
        try:
            fetched = await link.fetch(resource)
        except FetchError as err:
            words = offline_words(err, link.host)
            await unreachable(state, self.signal, words)
            return MoveOutcome(move, cause, 502, f"not sent: {words}")
        except ProtocolError as err:
            malformed(state, err)
            return MoveOutcome(move, cause, 502, f"the robot's reply is malformed: {err}")
        received = time.monotonic()
        state.heard(received)
        reply = fetched.reply
        round_trip = round(fetched.elapsed_s * 1000.0, 1)
        state.round_trip_ms = round_trip
        if reply.status != 200:
            wait: float | None = None
            if reply.status == 429:
                wait = retry_after_s(reply) or 1.0
                self._blocked_until = time.monotonic() + wait
                state.counters["rate_limited"] += 1
            said = body_text(reply.body, reply.reason)
            text = refusal_words(reply.status, said, state.move_rate_hz)
            state.banner = text
            await self.signal.bump()
            status = reply.status if reply.status in (403, 429) else 502
            return MoveOutcome(move, cause, status, text, None, wait, round_trip)
        motion = reply.header(MOTION_HEADER) or "ok"
        state.counters["moves"] += 1
        if motion != "ok":
            state.counters["refused"] += 1
        state.motion = motion
        state.banner = refusal_banner(reply, motion, self.hull())
        state.last_move = {"move": move.value, "cause": cause, "motion": motion}
        tick = tick_count(reply)
        if tick is not None:
            order, stamp = self.order.see(tick, reply.header(ROBOT_HEADER))
            self.take(FetchedReply(fetched, order, stamp, received, time.time(), move, cause))
        await self.signal.bump()
        return MoveOutcome(move, cause, 200, motion, motion, None, round_trip)
