"""``morduc-client foxglove``: the robot live in Foxglove until Ctrl-C.

One loop asks the robot for ``datilaserandimg.jpg`` at its frame rate (learnt from the
TickCount steps, or ``--rate``) and publishes each reply (:class:`LivePublisher`). A
``/cmd_vel`` Twist from a Foxglove client is one step, sent as ``datilaserandimg.<move>.jpg``
through the robot's move path with ``--token`` (so its access list, token and move rate
apply), at most :data:`PENDING_MOVES` waiting; each step's verdict goes out on ``/motion``:
the reply's ``X-Morduc-Motion``, or why it was not made (:func:`refusal`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
import time

from client.config import UsageError
from client.fetch import Fetched, HttpFetcher, fetch_camera_model
from client.foxglove.bridge import FoxgloveBridge, served_topics
from client.foxglove.live import LivePublisher
from client.foxglove.options import FoxgloveConfig
from client.foxglove.teleop import TeleopError, move_of
from client.output import RunStats
from client.pacing import Pacer
from client.plan import FetchError, RetryPolicy, parse_server_url
from client.ros.drive import DriveMessages
from client.ros.feeds import RobotDocuments
from client.ros.topics import Thinning
from client.session import run_session
from protocol.errors import ProtocolError
from protocol.reply import MorducReply
from protocol.resources import Extension, Move, Resource, Service

logger = logging.getLogger(__name__)

NAME = "morduc-client foxglove"
PENDING_MOVES = 2
"""Steps waiting beyond the one being made; a Twist past them is refused as busy."""
FRAME = Resource(Service.DATILASERANDIMG, None, Extension.JPG)


def _say(text: str) -> None:
    print(f"{NAME}: {text}", file=sys.stderr, flush=True)


def refusal(reply: MorducReply) -> str:
    """The ``/motion`` text of a move the robot refused before its move path (no verdict
    header): ``refused <status> <reason>: <the body's first line>``."""
    body = reply.body.decode("utf-8", "replace").strip().splitlines()
    said = f": {body[0][:200]}" if body else ""
    return f"refused {reply.status} {reply.reason}{said}"


class LiveDrive:
    """The fetch loop and the moves of one ``foxglove`` session."""

    def __init__(self, config: FoxgloveConfig, stats: RunStats) -> None:
        self.config = config
        self.stats = stats
        self.url = parse_server_url(config.url or "")
        self.moves: asyncio.Queue[Move] = asyncio.Queue(maxsize=PENDING_MOVES)
        self.stop = asyncio.Event()
        self.pacer = Pacer(config.rate)
        self.publisher: LivePublisher | None = None
        self.sent_moves = 0

    def on_twist(self, twist: tuple[float, float] | TeleopError) -> None:
        """A ``/cmd_vel`` message (in the event loop): queue its step, or say why not."""
        if isinstance(twist, TeleopError):
            self._verdict(f"refused cmd_vel: {twist}")
            return
        move = move_of(*twist)
        if move is None:
            return
        try:
            self.moves.put_nowait(move)
        except asyncio.QueueFull:
            self._verdict(f"refused busy: {PENDING_MOVES} steps are waiting already")

    def _verdict(self, text: str) -> None:
        if self.publisher is not None:
            self.publisher.verdict(text)

    async def main(self) -> None:
        """Serve until Ctrl-C or SIGTERM."""
        config = self.config
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.stop.set)
        picks = config.topic_picks()
        if config.topics is None:  # the bag's own default, less the fusion this does not do
            picks = (picks | {"diagnostics"}) - {"augmented"}
        drive = DriveMessages(picks=picks, max_pixels=config.max_pixels)
        try:
            bridge = FoxgloveBridge(config.host, config.port, served_topics(picks), self.on_twist)
        except RuntimeError as err:  # foxglove-sdk's FoxgloveError: the port is taken
            raise UsageError(f"cannot serve on {config.host}:{config.port}: {err}") from err
        no_retry = RetryPolicy(retries=0, backoff_s=0.0, timeout_s=config.timeout)
        diagnostics: asyncio.Task[None] | None = None
        try:
            async with (
                HttpFetcher(self.url, config.retry_policy) as frames,
                HttpFetcher(self.url, no_retry, config.token) as mover,
                RobotDocuments(self.url, config.timeout, config.max_json_bytes) as documents,
            ):
                thinning = Thinning(config.max_rate)
                self.publisher = publisher = LivePublisher(bridge, drive, documents, thinning)
                known = await fetch_camera_model(
                    self.url, config.retry_policy, config.max_json_bytes
                )
                await publisher.start(known.model)
                shown = f"[{config.host}]" if ":" in config.host else config.host
                _say(
                    f"Foxglove WebSocket on ws://{shown}:{bridge.port} for {self.url} "
                    f"(camera model: {known.source}; Ctrl-C stops)"
                )
                diagnostics = asyncio.create_task(publisher.diagnostics())
                await self._loop(frames, mover, publisher)
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
            if diagnostics is not None:
                diagnostics.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await diagnostics
            bridge.close()
            if self.publisher is not None:
                self.stats.frames = self.publisher.replies
                self.stats.malformed = self.publisher.malformed

    async def _next_move(self) -> Move | None:
        """A waiting step at once, else the first to come before the next frame is due."""
        with contextlib.suppress(asyncio.QueueEmpty):
            return self.moves.get_nowait()
        delay = self.pacer.delay_s(FRAME)
        if delay <= 0:
            return None
        waiting = asyncio.ensure_future(self.moves.get())
        stopping = asyncio.ensure_future(self.stop.wait())
        await asyncio.wait({waiting, stopping}, timeout=delay, return_when=asyncio.FIRST_COMPLETED)
        stopping.cancel()
        if waiting.done():
            return waiting.result()
        waiting.cancel()
        return None

    async def _loop(
        self, frames: HttpFetcher, mover: HttpFetcher, publisher: LivePublisher
    ) -> None:
        """Fetch and publish at once: the next frame is asked for while one is published."""
        queue: asyncio.Queue[Fetched | None] = asyncio.Queue(maxsize=1)
        fetching = asyncio.create_task(self._fetch(frames, mover, publisher, queue))
        try:
            while (fetched := await queue.get()) is not None:
                await publisher.reply(fetched.reply, fetched.resource, received_wall_s=time.time())
        finally:
            fetching.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await fetching

    async def _fetch(
        self,
        frames: HttpFetcher,
        mover: HttpFetcher,
        publisher: LivePublisher,
        queue: asyncio.Queue[Fetched | None],
    ) -> None:
        last_tick: int | None = None
        try:
            while not self.stop.is_set():
                move = await self._next_move()
                if self.stop.is_set():
                    return
                resource = Resource(Service.DATILASERANDIMG, move, Extension.JPG)
                await self.pacer.wait(resource)
                try:
                    fetched = await (mover if move is not None else frames).fetch(resource)
                except (FetchError, ProtocolError) as err:
                    if move is not None:
                        publisher.verdict(f"not sent: {err}")
                    logger.warning("%s", err)
                    await asyncio.sleep(self.config.backoff)
                    continue
                if move is not None:
                    self.sent_moves += 1
                if not self._fine(fetched, publisher):
                    continue
                self.pacer.observe(fetched.reply)
                tick = _tick_of(fetched.reply)
                if move is None and tick is not None and tick == last_tick:
                    continue  # the same frame again: published already
                last_tick = tick
                await queue.put(fetched)
        finally:
            await queue.put(None)

    def _fine(self, fetched: Fetched, publisher: LivePublisher) -> bool:
        """Whether a reply has a frame to publish; a refused move's verdict goes out here."""
        reply = fetched.reply
        if reply.status == 200:
            return True
        if fetched.resource.move is not None:
            publisher.verdict(refusal(reply))
        else:
            logger.warning("%s: status %d %s", fetched.resource.name, reply.status, reply.reason)
        return False


def _tick_of(reply: MorducReply) -> int | None:
    """The reply's TickCount; ``None`` without one or when its ``Server`` header does not
    parse (the publisher then says why)."""
    try:
        odometry = reply.odometry
    except ProtocolError:
        return None
    return odometry.tick_count_ms if odometry is not None else None


def run_foxglove(config: FoxgloveConfig) -> int:
    """``morduc-client foxglove``: the live server until Ctrl-C or SIGTERM; the exit code."""
    if config.url is None:
        raise UsageError("--url is required (or url = ... in the config)")
    try:
        parse_server_url(config.url)
    except ValueError as err:
        raise UsageError(str(err)) from err
    stats = RunStats()
    drive = LiveDrive(config, stats)
    code = run_session("foxglove", drive.main(), stats)
    _say(f"{stats.frames} frames published, {drive.sent_moves} steps sent")
    return code
