"""The console's fusion workers: each fetched frame fused once, published in the robot's order.

Moves' frames go first; of the stills only the newest waits (a newer one replaces it: the
fusion never falls behind the camera). Two workers fuse at once (OpenCV releases the GIL); a
frame is shown only if it is after the one shown (:func:`~client.teleguide.ordering.is_after`),
and a move's frame is always recorded. A worker whose fusion raises logs the failure once,
counts it, shows it on the page and goes on with the next frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from client.output import FrameWriter
from client.pipeline import AugmentedFrame, process_reply
from client.rosbag import DriveBag
from client.teleguide.clearance import Hull
from client.teleguide.events import FetchedReply
from client.teleguide.fetching import malformed
from client.teleguide.options import TeleguideConfig
from client.teleguide.ordering import FrameStamp, is_after
from client.teleguide.state import ChangeSignal, Failure, SessionState
from client.teleguide.telemetry import RateMeter, frame_telemetry
from protocol.camera import StereoHeadModel
from protocol.errors import ProtocolError

logger = logging.getLogger(__name__)

FUSION_WORKERS = 2
"""Frames fused at once (OpenCV releases the GIL): a frame is published only if newer."""


@dataclass(frozen=True, slots=True)
class LiveFrame:
    """One fused frame as every page gets it."""

    seq: int
    jpeg: bytes
    telemetry: dict[str, Any]
    record: dict[str, Any]
    """The frame's frames.jsonl record (as ``run`` writes it)."""
    stamp: FrameStamp
    received_s: float
    """When its reply arrived (``time.monotonic()``): the frame's age counts from here."""


class FusionWorkers:
    """Fuse what the fetch loop and the moves hand in; keep the newest frame for the pages."""

    def __init__(
        self,
        config: Callable[[], TeleguideConfig],
        camera: Callable[[], StereoHeadModel | None],
        hull: Callable[[], Hull],
        state: SessionState,
        signal: ChangeSignal,
        *,
        writer: FrameWriter | None = None,
        bag: DriveBag | None = None,
    ) -> None:
        self.config = config
        self.camera = camera
        self.hull = hull
        self.state = state
        self.signal = signal
        self.writer = writer
        self.bag = bag
        self.latest: LiveFrame | None = None
        self.fps = RateMeter()
        self._moves: list[FetchedReply] = []
        self._still: FetchedReply | None = None
        self._work = asyncio.Event()
        self._publish = asyncio.Lock()
        self._closing = False
        self._moving = 0
        """Moves sent and not answered yet: no still is started meanwhile."""

    def put(self, reply: FetchedReply) -> None:
        """Fuse ``reply`` next (a move's at once; a still replaces the one waiting)."""
        if reply.move is not None:
            self._moves.append(reply)
        else:
            if self._still is not None:
                self.state.counters["dropped"] += 1  # the fusion is behind the camera
            self._still = reply
        self._work.set()

    @contextlib.contextmanager
    def moving(self) -> Iterator[None]:
        """A move is on its way: the workers finish what they fuse and start no still, so
        that one is free the moment the move's frame comes (key to view, issue 33)."""
        self._moving += 1
        try:
            yield
        finally:
            self._moving -= 1
            self._work.set()

    def stop(self) -> None:
        """Let the workers end."""
        self._closing = True
        self._work.set()

    async def run(self) -> None:
        """One worker, until :meth:`stop`; restarted after any failure of its own."""
        while not self._closing:
            await self._work.wait()
            self._work.clear()
            while (reply := self._take()) is not None:
                try:
                    await self._fuse(reply)
                except Exception as err:  # any fault: counted, shown, and on to the next frame
                    self.failed("fusion", reply, err)

    def failed(self, kind: Failure, reply: FetchedReply, err: Exception) -> None:
        """Count, show and (the first time) log one failure on ``reply``'s frame."""
        text = f"{type(err).__name__}: {err}"
        if self.state.fail(kind, text):
            logger.error(
                "%s failed on %s (TickCount %d); going on with the next frame",
                kind,
                reply.fetched.resource.name,
                reply.stamp.tick_ms,
                exc_info=err,
            )

    def _take(self) -> FetchedReply | None:
        if self._moves:
            return self._moves.pop(0)
        if self._moving:
            return None  # the still waits (or is replaced) until the move's frame is in
        reply, self._still = self._still, None
        shown = self.latest
        if reply is not None and shown is not None and not is_after(reply.stamp, shown.stamp):
            self.state.counters["dropped"] += 1  # a move's newer frame was fused meanwhile
            return None
        return reply

    async def _fuse(self, reply: FetchedReply) -> None:
        config = self.config()
        shown = self.latest
        if reply.move is not None and shown is not None and reply.stamp == shown.stamp:
            frame = AugmentedFrame(  # a refused move answers with the frame already fused
                shown.jpeg, {**shown.record, "resource": reply.fetched.resource.name}
            )
        else:
            try:
                frame = await asyncio.to_thread(self._fuse_now, reply, config)
            except ProtocolError as err:
                malformed(self.state, err)
                return
        if reply.move is None and self.config().fusion is not config.fusion:
            self.state.counters["dropped"] += 1  # fused with the options just replaced
            return
        await self._publish_frame(reply, frame, config)

    def _fuse_now(self, reply: FetchedReply, config: TeleguideConfig) -> AugmentedFrame:
        fetched = reply.fetched
        return process_reply(
            fetched.reply,
            fetched.resource,
            config.fusion,
            config.jpeg_quality,
            fetched.elapsed_s,
            max_pixels=config.max_pixels,
            camera=self.camera(),
        )

    async def _publish_frame(
        self, reply: FetchedReply, frame: AugmentedFrame, config: TeleguideConfig
    ) -> None:
        async with self._publish:
            shown = self.latest
            newer = is_after(reply.stamp, shown.stamp if shown else None)
            if reply.move is None and not newer:
                self.state.counters["dropped"] += 1  # another worker published a newer one
                return
            telemetry = {
                **frame_telemetry(reply.fetched.reply, frame, config.fusion, self.hull()),
                "cause": reply.cause,
                "move": reply.move.value if reply.move else None,
                "motion": reply.motion,
            }
            record = {**frame.record, **self._console_keys(reply, telemetry)}
            await self._record(reply, frame.jpeg, record)
            self.state.counters["fused"] += 1
            if shown is None or reply.stamp != shown.stamp:
                self.fps.tick()
            if newer or shown is None or reply.stamp == shown.stamp:
                self.latest = LiveFrame(
                    self.signal.version + 1,
                    frame.jpeg,
                    telemetry,
                    record,
                    reply.stamp,
                    reply.received_s,
                )
            await self.signal.bump()

    def _console_keys(self, reply: FetchedReply, telemetry: dict[str, Any]) -> dict[str, Any]:
        """What the console adds to a frame's frames.jsonl record: the move that caused it,
        the hull's clearance along the path (the robot's verdict, else by the frame's laser)
        and the frame's age when it was fused (ms since its reply arrived)."""
        now = time.monotonic()
        safety = self.state.current_safety(now)
        estimate = telemetry["clearance"]
        if safety is not None:
            clearance = None if safety.clearance_mm is None else round(safety.clearance_mm)
        else:
            clearance = None if estimate is None else estimate["clearance_mm"]
        return {
            "cause": telemetry["cause"],
            "move": telemetry["move"],
            "motion": telemetry["motion"],
            "clearance_mm": clearance,
            "frame_age_ms": round((now - reply.received_s) * 1000.0, 1),
        }

    async def _record(self, reply: FetchedReply, jpeg: bytes, record: dict[str, Any]) -> None:
        """Write the frame to ``--out`` and ``--rosbag`` (a failure is counted, not fatal)."""
        try:
            if self.writer is not None:
                await asyncio.to_thread(self.writer.write, jpeg, record)
            if self.bag is not None:
                await asyncio.to_thread(
                    functools.partial(
                        self.bag.add_reply,
                        reply.fetched.reply,
                        reply.fetched.resource,
                        received_wall_s=reply.received_wall_s,
                        augmented_jpeg=jpeg,
                    )
                )
        except (OSError, ProtocolError) as err:
            self.failed("recording", reply, err)
