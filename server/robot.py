"""The robot: owns the sources, runs the frame loop, holds the latest Snapshot, makes moves.

One Snapshot per camera frame holds everything a reply can need from one instant: the
frame, the laser samples, the odometry, and its views' JPEGs, each encoded when first asked
for and then shared by every request and stream viewer (a frame nobody asks for is never
encoded; a camera that gives the same image again gets the same JPEG again). The loop
captures only while someone asks (:mod:`server.demand`); idle, it still reads the laser at
the laser's own rate. Handlers only pick parts of a Snapshot; capture, encoding and stepping
run on worker threads, never on the event loop.
"""

from __future__ import annotations

import asyncio
import bisect
import concurrent.futures
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt

from protocol.headers import NO_RETURN, LaserData, Odometry
from protocol.laserscan import LaserScan
from protocol.resources import Move
from server import images
from server.clock import ReplyClock, WallClock
from server.counters import Counters
from server.demand import Demand
from server.errors import DeviceError
from server.laser_rig import LaserRig, PrimaryRead
from server.safety import BLOCKED, OK, MotionGate, MotionVerdict, PosedScan, RangeScan
from server.sources.base import (
    CameraSource,
    DriveSource,
    DriveState,
    StereoFrame,
    close_each,
)
from server.views import VIEWS, View

log = logging.getLogger(__name__)

POSE_HISTORY = 256
"""Steps remembered, so that a scan is carried from the pose at which it was measured."""
CAMERA_RETRY_S = (0.1, 0.2, 0.5, 1.0)
"""Back-off between attempts to read a camera that failed."""
MAX_ENCODES = 4
"""Encodes queued or running beyond which the loop waits before its next capture: a busy
machine lowers the frame rate instead of piling up encodes (and the moves behind them)."""


class RobotStoppedError(Exception):
    """The robot is shutting down: no more snapshots."""


class UnavailableError(Exception):
    """A part a reply needs is not available now (the server answers 503)."""


@dataclass(frozen=True, slots=True)
class StepResult:
    """A move's reply snapshot and the ``X-Morduc-Motion`` verdict."""

    snapshot: Snapshot
    verdict: MotionVerdict


@dataclass(eq=False)
class Snapshot:
    """Everything one reply can need from one instant."""

    seq: int
    taken: float
    """``time.monotonic()`` when the frame was taken (its source's stamp), else when the
    laser-only capture began: a move waits for a snapshot taken after its step."""
    tick_count_ms: int
    frame: StereoFrame | None
    laser: LaserData | None
    laser_age_ms: float | None
    laser_stale: bool
    stereo_scan: LaserScan | None
    stereo_laser: LaserData | None
    drive: DriveState
    camera_error: str | None = None
    laser_error: str | None = None
    range_scans: tuple[RangeScan, ...] = ()
    """What the safety stop reads: each range sensor's latest scan, stamped with the time
    it was measured."""
    _views: dict[View, asyncio.Future[bytes]] = field(default_factory=dict, repr=False)
    replies: dict[str, tuple[bytes, Mapping[str, str]]] = field(default_factory=dict, repr=False)
    """Body and headers per resource name (and ``scan.json`` source), built once per
    snapshot by the handlers."""
    _odometry: Odometry | None = field(default=None, repr=False)

    def odometry(self) -> Odometry:
        """The ``Server`` header's odometry at this instant (built once)."""
        if self._odometry is not None:
            return self._odometry
        low = self.laser.min_mm if self.laser is not None else None
        self._odometry = Odometry(
            tick_count_ms=self.tick_count_ms,
            x_mm=self.drive.x_mm,
            y_mm=self.drive.y_mm,
            theta_deg=self.drive.theta_deg,
            collisions=self.drive.collisions,
            min_laser_mm=low if low is not None else NO_RETURN,
        )
        return self._odometry


class Robot:
    """Runs the frame loop over its sources and serialises moves."""

    def __init__(
        self,
        camera: CameraSource,
        drive: DriveSource,
        laser: LaserRig,
        *,
        jpeg_quality: int = 80,
        laser_max_age_ms: float = 500.0,
        move_timeout_s: float = 5.0,
        clock: ReplyClock | None = None,
    ) -> None:
        self.camera = camera
        self.drive = drive
        self.laser = laser
        self.jpeg_quality = jpeg_quality
        self.laser_max_age_ms = laser_max_age_ms
        self.move_timeout_s = move_timeout_s
        self.counters = Counters()
        """Written from the capture and work threads and the event loop."""
        self.latest: Snapshot | None = None
        self.clock: ReplyClock = clock or WallClock()
        self._seq = 0
        self._capture_pool = concurrent.futures.ThreadPoolExecutor(1, "morduc-capture")
        self._work_pool = concurrent.futures.ThreadPoolExecutor(2, "morduc-work")
        self._encode_pool = concurrent.futures.ThreadPoolExecutor(2, "morduc-encode")
        self._encoding = 0
        self._encoded = asyncio.Event()
        self._move_lock = asyncio.Lock()
        self._next: asyncio.Future[Snapshot] | None = None
        self._task: asyncio.Task[None] | None = None
        self._stopped = False
        self._camera_failures = 0
        self._camera_retry_at = 0.0
        self._camera_error = "no frame yet"
        self.idle_period_s = 1.0 / 30.0
        """How often laser-only snapshots are taken while the camera is down."""
        self.demand = Demand()
        """Who asks for frames; the loop sleeps while nobody does."""
        self.capturing = False
        """Whether the loop is taking snapshots now (someone asks)."""
        self._stale_seq = 0
        """Snapshots up to this one were taken before the loop last slept: not served."""
        self._frame_times: list[float] = []
        self._last_rate = 0.0
        self._laser_now = PrimaryRead()
        """The primary laser's latest read (capture or idle)."""
        self._image_views: dict[View, tuple[npt.NDArray[np.uint8], asyncio.Future[bytes]]] = {}
        """The last encode of each image-only view, with the image it was made from."""
        self._poses: list[tuple[float, DriveState]] = []
        """(when a step ended, the drive's state after it), oldest first; written under
        the move lock."""

    # -- life cycle ---------------------------------------------------------------------
    async def start(self) -> None:
        """Start the frame loop and wait for the first snapshot."""
        loop = asyncio.get_running_loop()
        self._next = loop.create_future()
        self._task = asyncio.create_task(self._frame_loop(), name="morduc-frame-loop")
        await self.wait_snapshot(timeout=10.0)

    async def stop(self) -> None:
        """End the frame loop and wake every waiter with :class:`RobotStoppedError`."""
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
        self._capture_pool.shutdown(wait=True, cancel_futures=True)
        self._work_pool.shutdown(wait=True, cancel_futures=True)
        self._encode_pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        """Close the sources the robot owns (blocking: after :meth:`stop`, off the loop);
        each once, the others still closed when one fails."""
        close_each((self.camera, self.drive, self.laser))

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self._stopped

    def tick_count_ms(self) -> int:
        """The TickCount of :attr:`clock`: by default ms since the server started."""
        return self.clock.tick_count_ms()

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name`` (safe from any thread)."""
        self.counters.count(name, n)

    def counter_values(self) -> dict[str, int]:
        """A consistent copy of the counters (safe from any thread)."""
        return self.counters.values()

    def frame_rate(self) -> float:
        """Snapshots per second over the last few seconds of capture (idle: the last run's)."""
        times = self._frame_times
        if len(times) < 2 or times[-1] == times[0]:
            return self._last_rate
        return (len(times) - 1) / (times[-1] - times[0])

    # -- the frame loop -----------------------------------------------------------------
    async def _frame_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while not self._stopped:
            if not self.demand.wanted():
                await self._idle(loop)
                continue
            self.capturing = True
            while self._encoding > MAX_ENCODES:
                self._encoded.clear()
                await self._encoded.wait()
            try:
                snapshot = await loop.run_in_executor(self._capture_pool, self._capture)
            except RuntimeError:
                if self._stopped:  # the pool shut down under us
                    return
                raise
            except Exception:  # a bug in a backend must not stop the robot's eyes
                self.count("capture_errors")
                log.exception("taking a snapshot failed")
                await asyncio.sleep(0.1)
                continue
            self._publish(snapshot)

    async def _idle(self, loop: asyncio.AbstractEventLoop) -> None:
        """Nobody asks: no frames until someone does; the laser is read at its own rate."""
        self.capturing = False
        self._stale_seq = self._seq
        self._last_rate = self.frame_rate()
        self._frame_times.clear()
        self.count("idle_periods")
        log.debug("nobody asks for frames: capture sleeps")
        source = self.laser.primary
        while not self._stopped and not self.demand.wanted():
            if source is not None:
                try:
                    await loop.run_in_executor(self._capture_pool, self._read_primary)
                except RuntimeError:
                    if self._stopped:  # the pool shut down under us
                        return
                    raise
            await self.demand.sleep(source.period_s if source is not None else None)

    def _publish(self, snapshot: Snapshot) -> None:
        self.latest = snapshot
        self.count("frames")
        self._frame_times.append(snapshot.taken)
        del self._frame_times[:-60]
        waiter, self._next = self._next, asyncio.get_running_loop().create_future()
        if waiter is not None and not waiter.done():
            waiter.set_result(snapshot)

    def _capture(self) -> Snapshot:
        """Take one snapshot (worker thread): frame, laser and odometry of one instant."""
        started = time.monotonic()
        frame: StereoFrame | None = None
        camera_error: str | None = None
        if started >= self._camera_retry_at:
            try:
                frame = self.camera.read()
                self._camera_failures = 0
            except Exception as err:  # any backend failure: retry with back-off
                frame = None
                self._camera_error = f"camera {self.camera.name}: {err}"
                self.count("camera_errors")
                delay = CAMERA_RETRY_S[min(self._camera_failures, len(CAMERA_RETRY_S) - 1)]
                self._camera_retry_at = time.monotonic() + delay
                self._camera_failures += 1
                if self._camera_failures in (1, 10) or self._camera_failures % 100 == 0:
                    log.warning(
                        "%s failed (%d in a row)",
                        self._camera_error,
                        self._camera_failures,
                        exc_info=not isinstance(err, DeviceError | OSError),
                    )
        if frame is None:
            camera_error = self._camera_error
            time.sleep(self.idle_period_s)  # laser-only snapshots at about the frame rate
        laser, age, laser_error = self._read_primary()
        rig = self.laser.compose(
            PrimaryRead(laser, self._laser_now.stamp, laser_error), age, frame, self.counters
        )
        return Snapshot(
            seq=self._next_seq(),
            taken=frame.stamp if frame is not None else started,
            tick_count_ms=self.tick_count_ms(),
            frame=frame,
            laser=rig.laser,
            laser_age_ms=rig.age_ms,
            laser_stale=rig.age_ms is None or rig.age_ms > self.laser_max_age_ms,
            stereo_scan=rig.stereo_scan,
            stereo_laser=rig.stereo_laser,
            drive=self.drive.state(),
            camera_error=camera_error,
            laser_error=rig.error,
            range_scans=rig.range_scans,
        )

    def _read_primary(self) -> tuple[LaserData | None, float | None, str | None]:
        """The primary laser's scan, its age (ms) and error now (worker thread)."""
        read = self.laser.read_primary(self.counters)
        if read is None:
            return None, None, None
        self._laser_now = read
        if read.laser is None or read.stamp is None:
            return None, None, read.error
        return read.laser, self.clock.laser_age_ms(read.stamp), None

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    # -- what handlers ask --------------------------------------------------------------
    def ready_snapshot(self) -> Snapshot | None:
        """The latest snapshot if it may answer now (taken since capture last slept), else
        ``None``: then :meth:`wait_snapshot` waits for a fresh one. Asking keeps the loop
        capturing. No coroutine: nearly every request is answered so."""
        self.demand.ask()
        latest = self.latest
        return latest if self._fresh(latest) else None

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

    async def step(self, move: Move, gate: MotionGate | None = None) -> StepResult:
        """Make one step (moves are serialised), then the first snapshot taken after it.

        ``gate``, when given, checks the step under the move lock against the latest
        snapshot's range scans, each carried from the pose at which it was measured (the
        pose history) to the drive's state now; a refused step leaves the latest snapshot
        as the reply's. A step after which the odometry did not change is ``blocked``.
        """
        loop = asyncio.get_running_loop()
        async with self._move_lock:
            before = await loop.run_in_executor(self._work_pool, self.drive.state)
            if not self._poses:
                self._poses.append((-math.inf, before))
            if gate is not None:
                latest = await self.wait_snapshot()
                verdict = self._check(gate, move, latest, before)
                if not verdict.allowed:
                    return StepResult(latest, verdict)
            after = await loop.run_in_executor(self._work_pool, self.drive.step, move)
            done = time.monotonic()
            self._poses.append((done, after))
            del self._poses[:-POSE_HISTORY]
            self.count("moves")
        moved = (after.x_mm, after.y_mm, after.theta_deg) != (
            before.x_mm,
            before.y_mm,
            before.theta_deg,
        )
        snapshot = await self.wait_snapshot(newer_than=done, timeout=self.move_timeout_s)
        return StepResult(snapshot, OK if moved else BLOCKED)

    def _check(
        self, gate: MotionGate, move: Move, latest: Snapshot, now: DriveState
    ) -> MotionVerdict:
        checked_at = time.monotonic()
        window_s = gate.limits.latency_ms / 1000.0
        posed = [
            PosedScan(scan, pose)
            for scan in latest.range_scans
            for pose in self.poses_between(scan.stamp - window_s, scan.stamp)
        ]
        return gate.check(
            move,
            posed,
            now,
            self.drive.geometry,
            sensors=len(self.laser.sensors),
            ages_ms=[max(0.0, (checked_at - p.scan.stamp) * 1000.0) for p in posed],
        )

    def pose_at(self, stamp: float) -> DriveState:
        """The odometry pose at ``time.monotonic()`` ``stamp``: after the last step that had
        ended by then (a scan measured during a step is carried from before it, so the
        step's travel counts against it). The oldest remembered pose before the history."""
        return self.poses_between(stamp, stamp)[0]

    def poses_between(self, start: float, end: float) -> list[DriveState]:
        """Every odometry pose the robot had from ``start`` to ``end`` (monotonic times),
        the pose at ``start`` first (see :meth:`pose_at`)."""
        history = self._poses
        if not history:
            return [self.drive.state()]
        first = bisect.bisect_right(history, start, key=lambda entry: entry[0])
        last = bisect.bisect_right(history, end, key=lambda entry: entry[0])
        return [history[max(0, first - 1)][1]] + [pose for _, pose in history[first:last]]

    async def view_jpeg(self, snapshot: Snapshot, view: View) -> bytes:
        """JPEG bytes of one view of ``snapshot``, encoded when first asked for, then shared.

        An image-only view of the same image as the previous encode reuses its JPEG.
        """
        future = snapshot._views.get(view)
        if future is None:
            self._check_view(snapshot, view)
            future = self._reused_view(snapshot, view)
            if future is None:
                loop = asyncio.get_running_loop()
                future = loop.run_in_executor(self._encode_pool, self._render_view, snapshot, view)
                self._encoding += 1
                future.add_done_callback(self._encode_done)
                if VIEWS[view].image_only and snapshot.frame is not None:
                    self._image_views[view] = (snapshot.frame.image, future)
            snapshot._views[view] = future
        try:
            return await asyncio.shield(future)
        except asyncio.CancelledError:
            if future.cancelled() and self._stopped:  # the work pool shut down under us
                raise RobotStoppedError() from None
            raise

    def _encode_done(self, _: asyncio.Future[bytes]) -> None:
        self._encoding -= 1
        self._encoded.set()

    def _reused_view(self, snapshot: Snapshot, view: View) -> asyncio.Future[bytes] | None:
        previous = self._image_views.get(view)
        if previous is None or snapshot.frame is None or previous[0] is not snapshot.frame.image:
            return None
        if previous[1].cancelled():
            return None
        self.count("jpeg_reuses")
        return previous[1]

    @staticmethod
    def _check_view(snapshot: Snapshot, view: View) -> None:
        """:class:`UnavailableError` naming the part ``view`` needs that ``snapshot`` lacks."""
        spec = VIEWS[view]
        if spec.needs_frame and snapshot.frame is None:
            raise UnavailableError(f"camera unavailable: {snapshot.camera_error or 'no frame'}")
        if spec.needs_laser and snapshot.laser is None:
            raise UnavailableError(snapshot.laser_error or "no laser scan yet")

    def _render_view(self, snapshot: Snapshot, view: View) -> bytes:
        spec = VIEWS[view]
        jpeg = images.encode_jpeg(spec.render(snapshot.frame, snapshot.laser), self.jpeg_quality)
        self.count(spec.counter)
        return jpeg

    def status(self) -> dict[str, Any]:
        """The robot's part of ``/status.json``."""
        snap = self.latest
        laser_source = self.laser.primary
        stats: dict[str, Any] = {}
        if laser_source is not None and hasattr(laser_source, "stats"):
            stats = dict(laser_source.stats())
        return {
            "tick_count_ms": self.tick_count_ms(),
            "frame_rate_hz": round(self.frame_rate(), 2),
            "capturing": self.capturing,
            "sources": {
                "camera": self.camera.name,
                "laser": laser_source.name if laser_source is not None else None,
                "laser_mode": self.laser.mode,
                "drive": self.drive.name,
            },
            "camera_error": snap.camera_error if snap else None,
            "camera": {"device": self.camera.stats()},
            "laser": {**self._laser_status(snap), "device": stats},
            "odometry": snap.odometry().to_dict() if snap else None,
            "counters": self.counter_values(),
        }

    def _laser_status(self, snap: Snapshot | None) -> dict[str, Any]:
        """The laser of the replies now: the primary's latest read (read while idle too)
        where it is the replies' laser, else the latest snapshot's, aged to now."""
        now = time.monotonic()
        laser: LaserData | None
        age: float | None
        if self.laser.mode in ("primary", "both") and self.laser.primary is not None:
            now_read = self._laser_now
            laser, stamp, error = now_read.laser, now_read.stamp, now_read.error
            age = None if stamp is None else max(0.0, (now - stamp) * 1000.0)
        elif snap is not None:
            laser, error = snap.laser, snap.laser_error
            age = (
                None
                if snap.laser_age_ms is None
                else (snap.laser_age_ms + max(0.0, now - snap.taken) * 1000.0)
            )
        else:
            laser, age, error = None, None, None
        return {
            "age_ms": None if age is None else round(age, 1),
            "stale": age is None or age > self.laser_max_age_ms,
            "error": error,
            "min_mm": laser.min_mm if laser is not None else None,
            "stereo_min_range_mm": None
            if self.laser.stereo is None
            else round(self.laser.stereo.min_range_mm),
        }
