"""``morduc-client run``: fetch frames live, fuse the laser onto them, write augmented JPEGs."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
import time
from collections.abc import Iterator

from client.camera import choose_registration
from client.config import ClientConfig
from client.fetch import Fetched, HttpFetcher, camera_for
from client.output import FrameWriter, Progress, RunStats
from client.pacing import Pacer, RepeatFilter
from client.pipeline import process_reply
from client.plan import parse_server_url
from client.restream import MjpegServer
from client.ros.feeds import DriveExtras
from client.rosbag import DriveBag
from client.session import (
    count_camera_problem,
    count_malformed,
    exit_code,
    fetch_plan,
    frame_writer,
    open_bag,
    plan_of,
    require_out,
    run_session,
)
from protocol.camera import StereoHeadModel
from protocol.errors import ProtocolError
from protocol.resources import Resource

logger = logging.getLogger(__name__)


class _Run:
    """One live run: a fetching task feeding a processing loop, two frames in flight."""

    def __init__(
        self,
        config: ClientConfig,
        writer: FrameWriter,
        stats: RunStats,
        bag: DriveBag | None = None,
    ) -> None:
        self.config = config
        self.writer = writer
        self.stats = stats
        self.bag = bag
        self.stop = asyncio.Event()
        self.fetcher = HttpFetcher(
            parse_server_url(config.url or ""), config.retry_policy, config.token
        )
        self.pacer = Pacer(config.rate)
        self.repeats = RepeatFilter()
        self.mjpeg: MjpegServer | None = None
        self.fusion = config.fusion
        self.camera: StereoHeadModel | None = None
        self.extras: DriveExtras | None = None

    def malformed(self, what: str, err: Exception) -> None:
        """Log, count and maybe give up on a malformed reply."""
        count_malformed(self.stats, self.config, what, err)

    async def produce(self, queue: asyncio.Queue[Fetched | None], plan: Iterator[Resource]) -> None:
        """Fetch the plan's resources, paced, until done, stopped or out of time."""
        try:
            replies = fetch_plan(
                self.fetcher, plan, self.config, self.stats, self.pacer, stop=self.stop
            )
            async with contextlib.aclosing(replies) as paced:
                async for _, fetched in paced:
                    await queue.put(fetched)
        finally:
            await queue.put(None)

    async def consume(self, queue: asyncio.Queue[Fetched | None], progress: Progress) -> None:
        """Fuse and write each fetched reply whose frame was not fused already."""
        config = self.config
        while (fetched := await queue.get()) is not None:
            try:
                fetched.reply.check(fetched.resource)
                if self.repeats.is_repeat(fetched.resource, fetched.reply):
                    self.stats.repeats += 1
                    logger.debug("%s: frame already fused, not again", fetched.resource.name)
                    continue
                frame = await asyncio.to_thread(
                    process_reply,
                    fetched.reply,
                    fetched.resource,
                    self.fusion,
                    config.jpeg_quality,
                    fetched.elapsed_s,
                    max_pixels=config.max_pixels,
                    camera=self.camera,
                )
            except ProtocolError as err:
                self.malformed(fetched.resource.name, err)
                continue
            self.repeats.use(fetched.resource, fetched.reply)
            await asyncio.to_thread(self.writer.write, frame.jpeg, frame.record)
            if self.bag is not None:
                await asyncio.to_thread(
                    self.bag.add_reply,
                    fetched.reply,
                    fetched.resource,
                    received_wall_s=time.time(),
                    augmented_jpeg=frame.jpeg,
                    augmented_eye=self.fusion.eye.value,
                )
                if self.extras is not None:
                    await self.extras.after_reply()
            self.stats.frames += 1
            progress.update(self.stats)
            if self.mjpeg is not None:
                await self.mjpeg.publish(frame.jpeg)

    async def main(self, plan: Iterator[Resource], total: int | None) -> None:
        """Run until the plan is done, Ctrl-C, the duration or an error."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):  # a service manager stops with SIGTERM
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self._interrupt)
        progress = Progress(total, "morduc-client run")
        queue: asyncio.Queue[Fetched | None] = asyncio.Queue(maxsize=2)
        try:
            if self.config.mjpeg_port is not None:
                self.mjpeg = MjpegServer(self.config.mjpeg_host, self.config.mjpeg_port)
                await self.mjpeg.start()
                print(f"morduc-client: augmented stream on {self.mjpeg.url}", file=sys.stderr)
            config = self.config
            known = await camera_for(
                config.fusion,
                config.camera_model,
                self.fetcher.base_url,
                config.retry_policy,
                config.max_json_bytes,
            )
            count_camera_problem(self.stats, config, known)
            self.fusion, chosen = choose_registration(config.fusion, known, "run")
            self.camera = known.model
            if self.bag is not None:
                self.bag.camera = known.model
            print(chosen, file=sys.stderr)
            async with (
                self.fetcher,
                DriveExtras(
                    self.fetcher.base_url, config.timeout, self.bag, None, config.max_json_bytes
                ) as self.extras,
            ):
                producer = asyncio.create_task(self.produce(queue, plan))
                try:
                    await self.consume(queue, progress)
                except BaseException:
                    producer.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await producer
                    raise
                await producer
        finally:
            progress.close()
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
            if self.mjpeg is not None:
                await self.mjpeg.stop()

    def _interrupt(self) -> None:
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stats.interrupted = True
        self.stop.set()
        logger.warning("interrupted: finishing the frame in flight (Ctrl-C again to quit now)")


def run_live(config: ClientConfig) -> int:
    """``morduc-client run``: fetch, fuse and write until done; returns the exit code."""
    out = require_out(config)
    plan, total = plan_of(config)
    stats = RunStats()
    bag = open_bag(config.rosbag, None, config)
    try:
        with frame_writer(out) as writer:
            session = _Run(config, writer, stats, bag).main(plan, total)
            code = run_session("run", session, stats)
    finally:
        if bag is not None:
            bag.close()
    print(stats.summary(out))
    return exit_code(stats, code)
