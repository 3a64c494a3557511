"""Whether anyone is asking for frames: the frame loop captures only while someone is.

A request (or an open stream's wait for its next frame) asks; the loop keeps capturing while
someone waits or asked within the last ``linger_s`` seconds, and sleeps otherwise until the
next ask wakes it. Everything here runs on the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Iterator

DEFAULT_LINGER_S = 1.0
"""Capture goes on this long after the last ask, so a client polling at 1 Hz or faster
never waits for a wake-up."""


class Demand:
    """Asks from handlers, read by the frame loop."""

    def __init__(self, linger_s: float = DEFAULT_LINGER_S) -> None:
        self.linger_s = linger_s
        self._asked_at = -float("inf")
        self._waiters = 0
        self._wake = asyncio.Event()

    def ask(self) -> None:
        """Someone wants a frame now (wakes a sleeping loop)."""
        self._asked_at = time.monotonic()
        self._wake.set()

    @contextlib.contextmanager
    def waiting(self) -> Iterator[None]:
        """Someone waits for the next frame: wanted for as long as the wait lasts."""
        self._waiters += 1
        self.ask()
        try:
            yield
        finally:
            self._waiters -= 1
            self._asked_at = time.monotonic()

    def wanted(self) -> bool:
        """Whether the loop should capture: someone waits, or asked within ``linger_s``."""
        return self._waiters > 0 or time.monotonic() - self._asked_at < self.linger_s

    async def sleep(self, timeout: float | None) -> None:
        """Sleep until the next ask, or ``timeout`` seconds (``None``: no limit)."""
        self._wake.clear()
        if self.wanted():
            return
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._wake.wait(), timeout)
