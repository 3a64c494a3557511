"""Which reply carries a new camera frame, and whether the robot behind it is still the same one.

Pure: no clock, no IO. A reply is named by its TickCount (docs/protocol.md section 3: ms since
the robot server started, unsigned 32-bit, wrapping) and, where the robot sends one, its run
identity (``X-Morduc-Robot``). :class:`FrameOrder` tells each one apart as a new frame, a
repeat of the newest, a late reply overtaken in flight, or the first frame of a restarted or
different robot, which starts a new *epoch*: every frame of an earlier epoch is older than any
of a later one, so a restart is never mistaken for the past (issue 33).
"""

from __future__ import annotations

import collections
import enum
from dataclasses import dataclass

from protocol.headers import TICK_WRAP

RESTART_BACKSTEP_MS = 1000
"""A TickCount this far (or more) behind the newest is a restarted robot, not a late reply.

Replies overtake one another only while in flight together (a still and a move's frame, a
few frame periods apart); a robot without a run identity that restarts less than this far
behind the old TickCount shows its first frames as late until it passes it."""
RETIRED_KEPT = 8
"""Run identities of robots left behind that are remembered: their late replies stay late."""


class Order(enum.Enum):
    """What a reply's frame is, next to the newest frame seen."""

    NEW = "new"
    """After the newest frame: show it."""
    REPEAT = "repeat"
    """The newest frame again (the robot had no newer one)."""
    LATE = "late"
    """Before the newest frame: a reply overtaken in flight, already outdated."""
    RESTART = "restart"
    """The first frame of a restarted or different robot: start over from it."""

    @property
    def fresh(self) -> bool:
        """Whether the frame is one not seen before that should be shown."""
        return self in (Order.NEW, Order.RESTART)


@dataclass(frozen=True, slots=True)
class FrameStamp:
    """Where a frame stands: the robot's epoch (counted by the console) and its TickCount."""

    epoch: int
    tick_ms: int


def tick_after(tick_ms: int, than_ms: int) -> bool:
    """Whether TickCount ``tick_ms`` is after ``than_ms`` (32-bit, wrapping)."""
    return 0 < (tick_ms - than_ms) % TICK_WRAP < TICK_WRAP // 2


def is_after(stamp: FrameStamp, than: FrameStamp | None) -> bool:
    """Whether the frame ``stamp`` comes after ``than`` (anything is after nothing)."""
    if than is None or stamp.epoch != than.epoch:
        return than is None or stamp.epoch > than.epoch
    return tick_after(stamp.tick_ms, than.tick_ms)


class FrameOrder:
    """The newest frame seen from one robot link, and the verdict on each next reply."""

    def __init__(self, restart_backstep_ms: int = RESTART_BACKSTEP_MS) -> None:
        if not 0 < restart_backstep_ms < TICK_WRAP // 2:
            raise ValueError(f"restart_backstep_ms out of range: {restart_backstep_ms}")
        self.restart_backstep_ms = restart_backstep_ms
        self.epoch = 0
        self.newest: FrameStamp | None = None
        self.robot: str | None = None
        """The run identity of the robot of this epoch, once a reply named one."""
        self._retired: collections.deque[str] = collections.deque(maxlen=RETIRED_KEPT)
        self._start_over = False

    def see(self, tick_ms: int, robot: str | None = None) -> tuple[Order, FrameStamp]:
        """Place the frame of TickCount ``tick_ms`` from the robot run ``robot``.

        New and restart frames become the newest; the stamp returned places the frame in
        its epoch (a late or repeated frame's stamp is never after the newest).
        """
        if not 0 <= tick_ms < TICK_WRAP:
            raise ValueError(f"TickCount out of range: {tick_ms}")
        if robot is not None and robot in self._retired:
            return Order.LATE, FrameStamp(-1, tick_ms)  # before every epoch of this link
        if robot is not None and self.robot is not None and robot != self.robot:
            return self._restart(tick_ms, robot)
        if robot is not None:
            self.robot = robot
        newest = self.newest
        if newest is None:
            order = Order.RESTART if self._start_over else Order.NEW
            self._start_over = False
            return self._take(order, tick_ms)
        step = (tick_ms - newest.tick_ms) % TICK_WRAP
        if step == 0:
            return Order.REPEAT, newest
        if step < TICK_WRAP // 2:
            return self._take(Order.NEW, tick_ms)
        if robot is not None or TICK_WRAP - step < self.restart_backstep_ms:
            return Order.LATE, FrameStamp(self.epoch, tick_ms)  # the same run: just late
        return self._restart(tick_ms, robot)

    def see_robot(self, robot: str) -> bool:
        """A reply without a frame (``/status.json``) named the robot run ``robot``; whether
        that is another robot (then the next frame starts a new epoch)."""
        if robot in self._retired:
            return False
        if self.robot is not None and robot != self.robot:
            self._retired.append(self.robot)
            self.forget()
            self.robot = robot
            return True
        self.robot = robot
        return False

    def forget(self) -> None:
        """Another URL from now on: its first frame is a restart, in a new epoch (the same
        robot under another name is welcome: its run is not retired)."""
        self.epoch += 1
        self.newest = None
        self.robot = None
        self._start_over = True

    def _restart(self, tick_ms: int, robot: str | None) -> tuple[Order, FrameStamp]:
        if self.robot is not None:
            self._retired.append(self.robot)
        self.epoch += 1
        self.robot = robot
        _, stamp = self._take(Order.RESTART, tick_ms)
        return Order.RESTART, stamp

    def _take(self, order: Order, tick_ms: int) -> tuple[Order, FrameStamp]:
        self.newest = FrameStamp(self.epoch, tick_ms)
        return order, self.newest
