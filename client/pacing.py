"""How often the client asks a Morduc server, and which replies it has already used.

One home for the client's timing decisions, shared by ``run``, ``record`` and the teleguide
console: :class:`Pacer` spaces requests (``--rate`` when given, else the server's frame
period learnt from the TickCount steps of its replies, and moves never faster than the
server's default move rate), :func:`retry_after_s` reads a 429/503's ``Retry-After``, and
:class:`RepeatFilter` tells a reply that carries the camera frame already used.
"""

from __future__ import annotations

import asyncio
import email.utils
import hashlib
import statistics
import time
from collections import deque
from collections.abc import Callable
from datetime import UTC, datetime

from protocol.errors import ProtocolError
from protocol.headers import TICK_WRAP
from protocol.reply import MorducReply
from protocol.resources import Resource

DEFAULT_MOVE_RATE_HZ = 8.0
"""Moves are asked at most this often: within the server's default ``--move-rate`` of 10/s."""
MAX_FRAME_PERIOD_S = 1.0
"""TickCount steps longer than this are pauses (an idle or restarted server), not frames."""
TICK_STEPS_KEPT = 16
"""The frame period is learnt from the last few TickCount steps seen."""
RETRY_AFTER_MAX_S = 30.0
"""A longer ``Retry-After`` is waited for this long, then asked again."""
_RETRY_AFTER_DIGITS = 10

Clock = Callable[[], float]


class Pacer:
    """Spaces the requests of one client.

    With ``rate_hz`` (``--rate``) every request waits ``1 / rate_hz`` after the previous one.
    Without it a still frame waits one frame period of the server, learnt by
    :meth:`observe` from the TickCount steps of its replies (no wait until two frames were
    seen), and a move waits at least ``1 / move_rate_hz``, so a scripted drive never meets
    the server's move rate limit.
    """

    def __init__(
        self,
        rate_hz: float | None = None,
        move_rate_hz: float = DEFAULT_MOVE_RATE_HZ,
        clock: Clock = time.monotonic,
    ) -> None:
        if rate_hz is not None and not rate_hz > 0:
            raise ValueError(f"rate must be positive, got {rate_hz!r}")
        if not move_rate_hz > 0:
            raise ValueError(f"move rate must be positive, got {move_rate_hz!r}")
        self.rate_hz = rate_hz
        self.move_rate_hz = move_rate_hz
        self._clock = clock
        self._last_request: float | None = None
        self._last_tick: int | None = None
        self._steps_ms: deque[int] = deque(maxlen=TICK_STEPS_KEPT)

    @property
    def frame_period_s(self) -> float | None:
        """The server's frame period as seen so far, ``None`` before two frames.

        The shortest recent TickCount step, so that a client that was slow for a while (and
        saw every second frame) catches up; steps under half the median are a late capture
        followed by a punctual one, not the period.
        """
        if not self._steps_ms:
            return None
        floor = statistics.median_low(self._steps_ms) / 2
        return min(step for step in self._steps_ms if step >= floor) / 1000.0

    def interval_s(self, resource: Resource) -> float:
        """The least time between the previous request and one for ``resource``."""
        if self.rate_hz is not None:
            return 1.0 / self.rate_hz
        if resource.move is not None:
            return 1.0 / self.move_rate_hz
        return self.frame_period_s or 0.0

    def delay_s(self, resource: Resource) -> float:
        """How long to wait now before asking for ``resource``."""
        if self._last_request is None:
            return 0.0
        return max(0.0, self._last_request + self.interval_s(resource) - self._clock())

    async def wait(self, resource: Resource) -> None:
        """Sleep until ``resource`` may be asked for, and count it as asked."""
        delay = self.delay_s(resource)
        if delay > 0:
            await asyncio.sleep(delay)
        self._last_request = self._clock()

    def observe(self, reply: MorducReply) -> None:
        """Learn the frame period from the TickCount of a reply (replies without one teach
        nothing)."""
        tick = tick_count(reply)
        if tick is None:
            return
        if self._last_tick is not None:
            step = (tick - self._last_tick) % TICK_WRAP
            if 0 < step <= MAX_FRAME_PERIOD_S * 1000:
                self._steps_ms.append(step)
        self._last_tick = tick


def tick_count(reply: MorducReply) -> int | None:
    """The TickCount of a reply's ``Server: Morduc/...`` header; ``None`` without (or with a
    malformed) one: the reply's check reports that."""
    try:
        odometry = reply.odometry
    except ProtocolError:
        return None
    return odometry.tick_count_ms if odometry is not None else None


def retry_after_s(reply: MorducReply, now: datetime | None = None) -> float | None:
    """The wait a ``Retry-After`` header asks for (seconds or an HTTP date), capped at
    :data:`RETRY_AFTER_MAX_S`; ``None`` when absent or unreadable."""
    value = (reply.header("retry-after") or "").strip()
    if not value:
        return None
    if value.isascii() and value.isdigit():
        if len(value) > _RETRY_AFTER_DIGITS:
            return RETRY_AFTER_MAX_S
        return min(float(value), RETRY_AFTER_MAX_S)
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError, IndexError):
        return None
    if when.tzinfo is None:
        return None
    seconds = (when - (now or datetime.now(UTC))).total_seconds()
    return min(max(0.0, seconds), RETRY_AFTER_MAX_S)


FrameKey = tuple[int, bytes]
"""A camera frame's identity: its TickCount and a digest of its body."""


def frame_key(reply: MorducReply) -> FrameKey | None:
    """The identity of the frame ``reply`` carries; ``None`` without a TickCount."""
    tick = tick_count(reply)
    if tick is None:
        return None
    return tick, hashlib.blake2b(reply.body, digest_size=16).digest()


class RepeatFilter:
    """Tells a reply whose frame (same TickCount and body) is the one last used for its
    service and extension, so that each camera frame is fused or saved once."""

    def __init__(self) -> None:
        self._used: dict[tuple[str, str], FrameKey] = {}

    def is_repeat(self, resource: Resource, reply: MorducReply) -> bool:
        """True when ``reply`` carries the frame last :meth:`use`\\ d for ``resource``."""
        key = frame_key(reply)
        return key is not None and self._used.get(_slot(resource)) == key

    def use(self, resource: Resource, reply: MorducReply) -> None:
        """Remember ``reply``'s frame as the one used for ``resource``."""
        key = frame_key(reply)
        if key is not None:
            self._used[_slot(resource)] = key


def _slot(resource: Resource) -> tuple[str, str]:
    return resource.service.value, resource.extension.value
