"""The frame loop: one snapshot per camera frame while someone asks, and who waits for one.

The loop captures only while someone asks (:mod:`server.demand`); idle, it still reads the
laser at the laser's own rate, and the first request after it slept waits for a fresh
snapshot. Capture runs on a thread of its own, never on the event loop; while the encoder
has too much queued, the loop waits before its next capture.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import time
from typing import TypeGuard

from server.capture import Capture
from server.counters import Counters
from server.demand import Demand
from server.encoder import ViewEncoder
from server.snapshot import RobotStoppedError, Snapshot, UnavailableError

log = logging.getLogger(__name__)

RATE_WINDOW = 60
"""Snapshots over which the frame rate is counted."""


class FrameLoop:
    """Runs :class:`Capture` in a loop and hands out the latest snapshot."""

    def __init__(self, capture: Capture, encoder: ViewEncoder, counters: Counters) -> None:
        self.capture = capture
        self.encoder = encoder
        self.counters = counters
        self.latest: Snapshot | None = None
        self.demand = Demand()
        """Who asks for frames; the loop sleeps while nobody does."""
        self.capturing = False
        """Whether the loop is taking snapshots now (someone asks)."""
        self._pool = concurrent.futures.ThreadPoolExecutor(1, "morduc-capture")
        self._next: asyncio.Future[Snapshot] | None = None
        self._task: asyncio.Task[None] | None = None
        self._stopped = False
        self._stale_seq = 0
        """Snapshots up to this one were taken before the loop last slept: not served."""
        self._frame_times: list[float] = []
        self._last_rate = 0.0

    # -- life cycle ---------------------------------------------------------------------
    async def start(self) -> None:
        """Start the loop and wait for the first snapshot."""
        loop = asyncio.get_running_loop()
        self._next = loop.create_future()
        self._task = asyncio.create_task(self._run(), name="morduc-frame-loop")
        await self.wait_snapshot(timeout=10.0)

    async def stop(self) -> None:
        """End the loop and wake every waiter with :class:`RobotStoppedError`."""
        self._stopped = True
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        if self._next is not None and not self._next.done():
            self._next.set_exception(RobotStoppedError())
            self._next.exception()  # mark retrieved: nobody may be waiting
        self._pool.shutdown(wait=True, cancel_futures=True)

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self._stopped

    def frame_rate(self) -> float:
        """Snapshots per second over the last few seconds of capture (idle: the last run's)."""
        times = self._frame_times
        if len(times) < 2 or times[-1] == times[0]:
            return self._last_rate
        return (len(times) - 1) / (times[-1] - times[0])

    # -- the loop -----------------------------------------------------------------------
    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while not self._stopped:
            if not self.demand.wanted():
                await self._idle(loop)
                continue
            self.capturing = True
            await self.encoder.backlog()
            try:
                snapshot = await loop.run_in_executor(self._pool, self.capture.take)
            except RuntimeError:
                if self._stopped:  # the pool shut down under us
                    return
                raise
            except Exception:  # a bug in a backend must not stop the robot's eyes
                self.counters.count("capture_errors")
                log.exception("taking a snapshot failed")
                await asyncio.sleep(0.1)
                continue
            self._publish(snapshot)

    async def _idle(self, loop: asyncio.AbstractEventLoop) -> None:
        """Nobody asks: no frames until someone does; the laser is read at its own rate."""
        self.capturing = False
        self._stale_seq = self.capture.seq
        self._last_rate = self.frame_rate()
        self._frame_times.clear()
        self.counters.count("idle_periods")
        log.debug("nobody asks for frames: capture sleeps")
        source = self.capture.laser.primary
        while not self._stopped and not self.demand.wanted():
            if source is not None:
                try:
                    await loop.run_in_executor(self._pool, self.capture.read_primary)
                except RuntimeError:
                    if self._stopped:  # the pool shut down under us
                        return
                    raise
            await self.demand.sleep(source.period_s if source is not None else None)

    def _publish(self, snapshot: Snapshot) -> None:
        self.latest = snapshot
        self.counters.count("frames")
        self._frame_times.append(snapshot.taken)
        del self._frame_times[:-RATE_WINDOW]
        waiter, self._next = self._next, asyncio.get_running_loop().create_future()
        if waiter is not None and not waiter.done():
            waiter.set_result(snapshot)

    # -- what handlers ask --------------------------------------------------------------
    def _fresh(self, snapshot: Snapshot | None) -> TypeGuard[Snapshot]:
        """Whether ``snapshot`` was taken since capture last slept (one before is stale)."""
        return snapshot is not None and snapshot.seq > self._stale_seq

    async def wait_snapshot(
        self, after_seq: int | None = None, newer_than: float | None = None, timeout: float = 5.0
    ) -> Snapshot:
        """The latest snapshot, or the first one after ``after_seq`` / taken after a time.

        Asking keeps the loop capturing; after it slept, the first snapshot taken since is
        awaited (a fresh frame, not the one from before the sleep).
        """
        self.demand.ask()
        deadline = time.monotonic() + timeout
        while True:
            latest = self.latest
            if (
                self._fresh(latest)
                and (after_seq is None or latest.seq > after_seq)
                and (newer_than is None or latest.taken >= newer_than)
            ):
                return latest
            if self._stopped or self._next is None:
                raise RobotStoppedError()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise UnavailableError(f"no new frame within {timeout:g} s")
            try:
                with self.demand.waiting():
                    await asyncio.wait_for(asyncio.shield(self._next), remaining)
            except TimeoutError:
                continue
