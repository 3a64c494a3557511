"""The time the replies tell: TickCount, the laser scan's age, the ``Date`` header.

:class:`WallClock` is the server's: TickCount in ms since start, real ages. :class:`StepClock`
(``--clock steps``) is for recordings that repeat byte for byte (``make fixtures``): its time
moves one frame period per step the robot makes and stands still otherwise, so TickCount,
``Date`` and the laser's age (always 0) follow the drive, not the machine's speed.
"""

from __future__ import annotations

import email.utils
import time
from collections.abc import Callable
from typing import Protocol

from protocol.headers import TICK_WRAP

STEP_EPOCH = 1_798_761_600.0
"""Where a :class:`StepClock`'s ``Date`` starts: 2027-01-01 00:00:00 UTC."""


class ReplyClock(Protocol):
    """What the robot asks of a clock."""

    def tick_count_ms(self) -> int:
        """The ``Server`` header's TickCount now."""
        ...

    def laser_age_ms(self, stamp: float) -> float:
        """The age of a scan read at ``time.monotonic()`` ``stamp``, in ms."""
        ...

    def http_date(self) -> str | None:
        """The ``Date`` header of replies now; ``None`` leaves it to aiohttp."""
        ...


class WallClock:
    """TickCount in ms since start, wrapping at 2**32 like GetTickCount; real ages."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def tick_count_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000.0) % TICK_WRAP

    def laser_age_ms(self, stamp: float) -> float:
        return max(0.0, (time.monotonic() - stamp) * 1000.0)

    def http_date(self) -> str | None:
        return None


class StepClock:
    """Time that moves ``period_ms`` per step made (``steps()`` counts them), else stands."""

    def __init__(self, steps: Callable[[], int], period_ms: float) -> None:
        self._steps = steps
        self.period_ms = period_ms

    def tick_count_ms(self) -> int:
        return round(self._steps() * self.period_ms) % TICK_WRAP

    def laser_age_ms(self, stamp: float) -> float:
        return 0.0  # no time passes between a scan and the snapshot that carries it

    def http_date(self) -> str | None:
        return email.utils.formatdate(
            STEP_EPOCH + self._steps() * self.period_ms / 1000.0, usegmt=True
        )
