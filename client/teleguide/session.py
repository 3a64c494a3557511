"""The console's link to one robot, put together: fetch loops, fusion workers, moves, feeds.

The pieces each do one job: :class:`~client.teleguide.fetching.StillLoop` (one request per
camera frame while anyone watches), :class:`~client.teleguide.fetching.Heartbeat` (the
robot's status once a second), :class:`~client.teleguide.fetching.SafetyWatch` (the verdicts
before the move), :class:`~client.teleguide.fusing.FusionWorkers`,
:class:`~client.teleguide.moves.MoveForwarder`, and the pure
:class:`~client.teleguide.ordering.FrameOrder` and :mod:`~client.teleguide.liveness`.
Other consumers of the fetched replies subscribe to :attr:`RobotSession.replies` and
:attr:`RobotSession.verdicts`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Coroutine
from typing import Any

from client.output import FrameWriter
from client.rosbag import DriveBag
from client.teleguide.clearance import Hull
from client.teleguide.consumers import Consumers
from client.teleguide.events import FetchedReply, MoveOutcome
from client.teleguide.feed import Feed
from client.teleguide.fetching import Heartbeat, SafetyWatch, StillLoop
from client.teleguide.fusing import FUSION_WORKERS, FusionWorkers, LiveFrame
from client.teleguide.head import HeadCamera
from client.teleguide.link import RobotLink
from client.teleguide.liveness import Liveness
from client.teleguide.moves import MOVE_RATE_MARGIN, MoveForwarder
from client.teleguide.options import TeleguideConfig
from client.teleguide.ordering import FrameOrder
from client.teleguide.report import page_status
from client.teleguide.state import ChangeSignal, SessionState, liveness
from protocol.resources import Move

logger = logging.getLogger(__name__)

LINK_FIELDS = ("url", "token", "timeout")
"""Options whose change opens a new link to the robot."""


class RobotSession:
    """The console's link to one robot: what the pages show and the moves they send."""

    def __init__(
        self,
        config: TeleguideConfig,
        writer: FrameWriter | None = None,
        notice: Callable[[str], None] | None = None,
        bag: DriveBag | None = None,
    ) -> None:
        self.config = config
        self.writer = writer
        self.bag = bag
        self.notice = notice or (lambda text: logger.warning("%s", text))
        self.state = SessionState(notice=self.notice)
        self.signal = ChangeSignal()
        self.order = FrameOrder()
        self.head = HeadCamera(self.notice, bag)
        self.consumers = Consumers(
            writer is not None or bag is not None, lambda: self.replies.wants_frames
        )
        self.options_version = 0
        """Bumped when the options change (a page then reloads its form)."""
        self.link: RobotLink | None = None
        self.fusion = FusionWorkers(
            lambda: self.config,
            lambda: self.head.model,
            self.hull,
            self.state,
            self.signal,
            writer=writer,
            bag=bag,
        )
        self.stills = StillLoop(
            self,
            self.state,
            self.order,
            self.signal,
            wanted=self.consumers.want_frames,
            take=self._fetched,
            backoff_s=config.backoff,
        )
        self.replies: Feed[FetchedReply] = Feed(self.stills.wake)
        """Every fetched reply carrying a frame not seen before, and every move's reply."""
        self.verdicts: Feed[MoveOutcome] = Feed()
        """Every move's outcome, sent or not."""
        self.heartbeat = Heartbeat(self, self.state, self.order, self.signal, self._restarted)
        self.safety = SafetyWatch(self, self.state, self.signal, lambda: self.consumers.pages > 0)
        self.moves = MoveForwarder(
            self.state,
            self.order,
            self.signal,
            verdicts=self.verdicts,
            liveness=self.liveness,
            hull=self.hull,
            take=self._fetched,
        )
        self._tasks: list[asyncio.Task[None]] = []
        self._newest: FetchedReply | None = None

    @property
    def latest(self) -> LiveFrame | None:
        """The newest fused frame."""
        return self.fusion.latest

    @property
    def version(self) -> int:
        """Bumped on every new frame or state change; pages wait for it to move."""
        return self.signal.version

    @property
    def closing(self) -> bool:
        """Whether :meth:`stop` was called."""
        return self.signal.closing

    @property
    def repeat_hz(self) -> float:
        """How often a held key repeats: ``--repeat-hz``, never above the robot's move rate."""
        return min(self.config.repeat_hz, self.state.move_rate_hz / MOVE_RATE_MARGIN)

    def liveness(self) -> Liveness:
        """Whether the view is live now, the shown frame's age and why.

        The frame "shown" is the newest fused one while anything fuses (a page, ``--out``,
        ``--rosbag``), else the newest fetched one (what a feed subscriber sees).
        """
        shown = self.latest if self.consumers.fuse() else self._newest
        return liveness(self.state, shown, self._newest, self.order.epoch, time.monotonic())

    def hull(self) -> Hull:
        """The robot's hull and stop, as its ``/status.json`` says (defaults where silent)."""
        return Hull.of(self.state.robot_status.settings)

    def status(self) -> dict[str, Any]:
        """The session's state for the pages (JSON-ready)."""
        return page_status(self)

    async def start(self) -> None:
        """Open the link and start the loops and the fusion workers."""
        self.link = await self._open(self.config)
        self._spawn(self.stills.run(), "teleguide-stills")
        self._spawn(self.heartbeat.run(), "teleguide-heartbeat")
        self._spawn(self.safety.run(), "teleguide-safety")
        for index in range(FUSION_WORKERS):
            self._spawn(self.fusion.run(), f"teleguide-fusion-{index}")

    async def stop(self) -> None:
        """Stop the loops and close the link; idempotent."""
        self.signal.closing = True
        self.fusion.stop()
        self.stills.wake()
        tasks, self._tasks = self._tasks, []
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        link, self.link = self.link, None
        if link is not None:
            await link.close()
        self.replies.close()
        self.verdicts.close()
        await self.signal.bump()

    async def wait_change(self, seen: int, timeout: float = 10.0) -> int:
        """Wait until :attr:`version` passes ``seen`` (or ``timeout``); the version now."""
        return await self.signal.wait(seen, timeout)

    def watching(self) -> contextlib.AbstractContextManager[None]:
        """A page is open for as long as this lasts: every camera frame is fetched."""
        return self.consumers.page(self._page_opened)

    def _page_opened(self) -> None:
        self.stills.wake()
        self.safety.wake()

    async def reconfigure(self, config: TeleguideConfig) -> None:
        """Use ``config`` from the next frame on; a new robot URL or token reconnects."""
        old, self.config = self.config, config
        self.options_version += 1
        relink = any(getattr(old, name) != getattr(config, name) for name in LINK_FIELDS)
        if relink and self._tasks:
            stale, self.link = self.link, await self._open(config)
            if old.url != config.url:
                self.order.forget()
                self.head.forget()
            if stale is not None:  # after its requests in flight are answered
                self._spawn(self._close_later(stale, old.timeout), "teleguide-close-link")
            self.heartbeat.wake()
        self.stills.wake()
        await self.signal.bump()

    async def move(self, move: Move, cause: str | None) -> MoveOutcome:
        """Forward one move to the robot (if live, within its move rate); the outcome."""
        with self.fusion.moving():
            outcome = await self.moves.move(self.link, move, cause)
        if outcome.sent:
            self.safety.wake()
        return outcome

    def _fetched(self, reply: FetchedReply) -> None:
        """A fresh frame (or a move's reply): to the subscribers and the fusion."""
        if reply.order.fresh:
            self._newest = reply
        self.replies.publish(reply)
        if self.consumers.fuse():
            self.fusion.put(reply)
        if not self.head.asked and self.link is not None:
            self._spawn(self._learn_camera(self.link), "teleguide-camera")

    def _restarted(self) -> None:
        """The heartbeat met another run of the robot: learn its camera again."""
        self.head.forget()
        self.stills.wake()

    async def _open(self, config: TeleguideConfig) -> RobotLink:
        link = RobotLink(config)
        await link.open()
        return link

    def _spawn(self, work: Coroutine[Any, Any, None], name: str) -> None:
        self._tasks = [task for task in self._tasks if not task.done()]
        self._tasks.append(asyncio.create_task(work, name=name))

    async def _learn_camera(self, link: RobotLink) -> None:
        problem = await self.head.learn(link, self.config)
        if problem is not None and self.state.fail("document", problem):
            logger.warning("%s", problem)
        if link is not self.link:  # the URL changed meanwhile: that was another robot's
            self.head.forget()
        await self.signal.bump()

    async def _close_later(self, link: RobotLink, after_s: float) -> None:
        try:
            await asyncio.sleep(after_s)
        finally:  # at the latest when the console stops
            await link.close()
