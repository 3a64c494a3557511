"""What the console's link to the robot publishes: each fetched reply and each move's verdict.

A second consumer of the console's fetch loop (a live Foxglove bridge) subscribes to
``RobotSession.replies`` and ``RobotSession.verdicts`` (:class:`~client.teleguide.feed.Feed`)
instead of fetching again.
"""

from __future__ import annotations

from dataclasses import dataclass

from client.fetch import Fetched
from client.teleguide.ordering import FrameStamp, Order
from protocol.names import MOTION_HEADER
from protocol.resources import Move


@dataclass(frozen=True, slots=True)
class FetchedReply:
    """A reply carrying a camera frame the console had not seen (a still or a move's frame)."""

    fetched: Fetched
    order: Order
    """``NEW`` or ``RESTART`` for a still; a move's reply may also be ``REPEAT`` or ``LATE``
    (a refused move answers with the frame already shown)."""
    stamp: FrameStamp
    received_s: float
    """``time.monotonic()`` when it arrived."""
    received_wall_s: float
    """``time.time()`` when it arrived."""
    move: Move | None = None
    cause: str | None = None
    """What pressed the move: ``key ArrowUp``, ``button fow``, ..."""

    @property
    def motion(self) -> str | None:
        """The robot's verdict on the move (``X-Morduc-Motion``); ``None`` for a still."""
        if self.move is None:
            return None
        return self.fetched.reply.header(MOTION_HEADER) or "ok"


@dataclass(frozen=True, slots=True)
class MoveOutcome:
    """What became of one move: the console's status for the page, the text said, and the
    robot's verdict when the move was sent."""

    move: Move
    cause: str | None
    status: int
    """200 sent (``motion`` says what the robot did), 409 not sent (the view is not live),
    429 wait (``retry_after_s``), 403 refused by the robot, 502/503 no robot."""
    text: str
    motion: str | None = None
    retry_after_s: float | None = None
    round_trip_ms: float | None = None

    @property
    def sent(self) -> bool:
        """Whether the robot received the move and answered it with a verdict."""
        return self.motion is not None
