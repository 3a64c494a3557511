"""The robot: owns the sources, puts the frame loop, the encoder and the pose history
together, and makes moves.

One :class:`~server.snapshot.Snapshot` per camera frame (:mod:`server.capture`, run by
:mod:`server.frame_loop` while someone asks) holds everything a reply can need from one
instant; its views are encoded once each, when first asked for (:mod:`server.encoder`).
Handlers only pick parts of a snapshot. A move takes the move lock, is checked by the
safety stop against each sensor's scan carried from where it was measured
(:mod:`server.poses`), makes one step and answers with the first snapshot taken after it.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import time
from dataclasses import dataclass

from protocol.resources import Move
from server.capture import CAMERA_RETRY_S, Capture
from server.clock import ReplyClock, WallClock
from server.counters import Counters
from server.demand import Demand
from server.encoder import MAX_ENCODES, ViewEncoder
from server.frame_loop import FrameLoop
from server.laser_rig import LaserRig, PrimaryRead
from server.poses import POSE_HISTORY, PoseHistory
from server.safety import BLOCKED, OK, MotionGate, MotionVerdict, PosedScan
from server.snapshot import RobotStoppedError, Snapshot, UnavailableError
from server.sources.base import CameraSource, DriveSource, DriveState, close_each
from server.status import Document, robot_status
from server.views import View

__all__ = [
    "CAMERA_RETRY_S",
    "MAX_ENCODES",
    "POSE_HISTORY",
    "Robot",
    "RobotStoppedError",
    "Snapshot",
    "StepResult",
    "UnavailableError",
]


@dataclass(frozen=True, slots=True)
class StepResult:
    """A move's reply snapshot and the ``X-Morduc-Motion`` verdict."""

    snapshot: Snapshot
    verdict: MotionVerdict


class Robot:
    """The robot's sources and the parts that serve them; serialises moves."""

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
        self.laser_max_age_ms = laser_max_age_ms
        self.move_timeout_s = move_timeout_s
        self.counters = Counters()
        """Written from the capture and work threads and the event loop."""
        self.clock: ReplyClock = clock or WallClock()
        self.poses = PoseHistory()
        """The odometry after each step, written under the move lock."""
        self.encoder = ViewEncoder(self.counters, jpeg_quality)
        self.capture = Capture(
            camera,
            drive,
            laser,
            self.counters,
            clock=self.clock,
            laser_max_age_ms=laser_max_age_ms,
        )
        self.frames = FrameLoop(self.capture, self.encoder, self.counters)
        self._work_pool = concurrent.futures.ThreadPoolExecutor(2, "morduc-work")
        self._move_lock = asyncio.Lock()

    # -- life cycle ---------------------------------------------------------------------
    async def start(self) -> None:
        """Start the frame loop and wait for the first snapshot."""
        await self.frames.start()

    async def stop(self) -> None:
        """End the frame loop and wake every waiter with :class:`RobotStoppedError`."""
        await self.frames.stop()
        self._work_pool.shutdown(wait=True, cancel_futures=True)
        self.encoder.shutdown()

    def close(self) -> None:
        """Close the sources the robot owns (blocking: after :meth:`stop`, off the loop);
        each once, the others still closed when one fails."""
        close_each((self.camera, self.drive, self.laser))

    @property
    def stopped(self) -> bool:
        """True once :meth:`stop` was called."""
        return self.frames.stopped

    # -- what the parts know ------------------------------------------------------------
    @property
    def latest(self) -> Snapshot | None:
        """The latest snapshot taken (served or not)."""
        return self.frames.latest

    @property
    def demand(self) -> Demand:
        """Who asks for frames (see :mod:`server.demand`)."""
        return self.frames.demand

    @property
    def capturing(self) -> bool:
        """Whether the loop is taking snapshots now (someone asks)."""
        return self.frames.capturing

    @property
    def idle_period_s(self) -> float:
        """How often laser-only snapshots are taken while the camera is down."""
        return self.capture.idle_period_s

    @idle_period_s.setter
    def idle_period_s(self, seconds: float) -> None:
        self.capture.idle_period_s = seconds

    @property
    def laser_now(self) -> PrimaryRead:
        """The primary laser's latest read (read while idle too)."""
        return self.capture.laser_now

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
        return self.frames.frame_rate()

    def status(self) -> Document:
        """The robot's part of ``/status.json``."""
        return robot_status(self)

    # -- what handlers ask --------------------------------------------------------------
    async def wait_snapshot(
        self, after_seq: int | None = None, newer_than: float | None = None, timeout: float = 5.0
    ) -> Snapshot:
        """The latest snapshot, or the first one after ``after_seq`` / taken after a time."""
        return await self.frames.wait_snapshot(after_seq, newer_than, timeout)

    async def view_jpeg(self, snapshot: Snapshot, view: View) -> bytes:
        """JPEG bytes of one view of ``snapshot``, encoded once and shared."""
        return await self.encoder.jpeg(snapshot, view)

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
            self.poses.begin(before)
            if gate is not None:
                latest = await self.wait_snapshot()
                verdict = self._check(gate, move, latest, before)
                if not verdict.allowed:
                    return StepResult(latest, verdict)
            after = await loop.run_in_executor(self._work_pool, self.drive.step, move)
            done = time.monotonic()
            self.poses.add(done, after)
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
            for pose in self.poses.between(scan.stamp - window_s, scan.stamp) or [now]
        ]
        return gate.check(
            move,
            posed,
            now,
            self.drive.geometry,
            sensors=len(self.laser.sensors),
            ages_ms=[max(0.0, (checked_at - p.scan.stamp) * 1000.0) for p in posed],
        )
