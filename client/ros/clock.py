"""Stamps from TickCount: the robot's own clock, unwrapped, on the wall-clock timeline."""

from __future__ import annotations

from protocol.headers import TICK_WRAP

_WRAP_WINDOW_MS = 3_600_000
"""A TickCount falling back from within this of 2**32 wrapped; from lower, the robot restarted."""


class TickClock:
    """Stamps in ns: TickCount unwrapped across its 32-bit wrap, after the first reply's wall time.

    A count smaller than the last is a wrap when the last was within an hour of 2**32, else
    the robot restarted: the clock then starts again from that reply's wall time (counted in
    :attr:`restarts`). A reply without TickCount (``laser.txt``) takes the last stamp, or its
    wall time before any TickCount was seen, so it never moves the TickCount timeline.

    >>> clock = TickClock()
    >>> clock.stamp_ns(TICK_WRAP - 10, 10**9), clock.stamp_ns(5, 10**9), clock.stamp_ns(None, 0)
    (1000000000, 1015000000, 1015000000)
    """

    def __init__(self) -> None:
        self.first_wall_ns: int | None = None
        self.first_tick_ms: int | None = None
        self.restarts = 0
        self._anchor_ns = 0
        self._anchor_tick_ms = 0
        self._wraps = 0
        self._last_tick_ms: int | None = None
        self._last_ns = 0

    def stamp_ns(self, tick_count_ms: int | None, wall_ns: int) -> int:
        """The stamp of a reply with this TickCount (or none) that arrived at ``wall_ns``."""
        if self.first_wall_ns is None:
            self.first_wall_ns = self._anchor_ns = wall_ns
        if tick_count_ms is None:  # laser.txt: the last stamp, or the wall's before any tick
            stamp = wall_ns if self.first_tick_ms is None else self._last_ns
        else:
            if self.first_tick_ms is None:
                self.first_tick_ms = self._anchor_tick_ms = tick_count_ms
            elif self._last_tick_ms is not None and tick_count_ms < self._last_tick_ms:
                if self._last_tick_ms > TICK_WRAP - _WRAP_WINDOW_MS:
                    self._wraps += 1
                else:  # the robot restarted: its ticks begin again
                    self._anchor_ns = max(self._last_ns, wall_ns)
                    self._anchor_tick_ms, self._wraps = tick_count_ms, 0
                    self.restarts += 1
            self._last_tick_ms = tick_count_ms
            stamp = self._on_timeline(tick_count_ms)
        self._last_ns = max(self._last_ns, stamp)
        return self._last_ns

    def stamp_of(self, tick_count_ms: int) -> int | None:
        """The stamp of a measurement taken at ``tick_count_ms`` of the robot's present run
        (a frame's stereo scan, named by its ``ETag``), without moving the clock; ``None``
        before the first reply's TickCount anchored it.

        >>> clock = TickClock()
        >>> clock.stamp_of(5), clock.stamp_ns(100, 10**9), clock.stamp_of(90)
        (None, 1000000000, 990000000)
        """
        if self.first_tick_ms is None:
            return None
        last = self._last_tick_ms
        wraps = self._wraps
        if last is not None and tick_count_ms > last + TICK_WRAP // 2 and wraps > 0:
            wraps -= 1  # measured just before the wrap the clock has already seen
        elif last is not None and tick_count_ms < last - TICK_WRAP // 2:
            wraps += 1  # measured just after a wrap the clock has not seen yet
        elapsed_ms = tick_count_ms + wraps * TICK_WRAP - self._anchor_tick_ms
        return self._anchor_ns + elapsed_ms * 1_000_000

    def _on_timeline(self, tick_count_ms: int) -> int:
        elapsed_ms = tick_count_ms + self._wraps * TICK_WRAP - self._anchor_tick_ms
        return self._anchor_ns + elapsed_ms * 1_000_000
