"""The console's requests to the robot, as few as the consumers need (issue 33's cost).

- :class:`StillLoop`: while anyone wants frames (a page, ``--out``, ``--rosbag``, a feed
  subscriber), one request per camera frame: each still names the newest frame's ``ETag`` in
  ``If-None-Match``, which the robot holds until its next frame (docs/protocol.md section 3).
  Nobody wants frames: no still at all, and the robot's capture sleeps.
- :class:`Heartbeat`: ``/status.json`` once a second, always: reachability, the robot's run
  identity (a restart), its rates, step and stop.
- :class:`SafetyWatch`: ``/safety.json`` a few times a second while a page is open, and at
  once after each move: the verdict each move would get now.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Protocol

import aiohttp

from client.fetch import Fetched
from client.pacing import Pacer, retry_after_s, tick_count
from client.plan import FetchError
from client.teleguide.events import FetchedReply
from client.teleguide.link import RobotLink, Unpublished
from client.teleguide.ordering import FrameOrder, Order
from client.teleguide.state import ChangeSignal, SessionState
from protocol.errors import ProtocolError
from protocol.names import ROBOT_HEADER
from protocol.resources import Extension, Resource, Service

logger = logging.getLogger(__name__)

STILL = Resource(Service.DATILASERANDIMG, None, Extension.JPG)
HEARTBEAT_S = 1.0
"""How often ``/status.json`` is read (the only request while nobody watches)."""
SAFETY_EVERY_S = 0.2
"""How often ``/safety.json`` is read while a page is open (and after each move)."""
UNPUBLISHED_RETRY_S = 10.0
"""A robot without ``/safety.json`` is asked again this seldom."""
RECONNECT_MAX_S = 2.0
MIN_PERIOD_S = 1.0 / 240.0
DOCUMENT_ERRORS = (OSError, TimeoutError, aiohttp.ClientError)


class Link(Protocol):
    """Where the loops find the robot link of now (it changes with the URL)."""

    @property
    def link(self) -> RobotLink | None: ...

    @property
    def closing(self) -> bool: ...


def body_text(body: bytes, fallback: str) -> str:
    """The first line of a text body (at most 300 bytes of it), else ``fallback``."""
    text = body[:300].decode("utf-8", "replace").strip()
    return text.splitlines()[0] if text else fallback


class StillLoop:
    """Fetch each camera frame once while :attr:`wanted` says someone wants frames."""

    def __init__(
        self,
        owner: Link,
        state: SessionState,
        order: FrameOrder,
        signal: ChangeSignal,
        *,
        wanted: Callable[[], bool],
        take: Callable[[FetchedReply], None],
        backoff_s: float,
    ) -> None:
        self.owner = owner
        self.state = state
        self.order = order
        self.signal = signal
        self.wanted = wanted
        self.take = take
        """Receives each fresh frame's reply."""
        self.backoff_s = backoff_s
        self._wake = asyncio.Event()
        self._etag: str | None = None

    def wake(self) -> None:
        """Someone wants frames now (a page opened, a URL changed)."""
        self._etag = None
        self._wake.set()

    async def run(self) -> None:
        """Until the session closes."""
        delay = self.backoff_s
        pacer = Pacer()
        repeated = False
        while not self.owner.closing:
            link = self.owner.link
            if link is None or not self.wanted():
                self._wake.clear()
                await self._wake.wait()
                continue
            period = max(MIN_PERIOD_S, pacer.frame_period_s or self.state.frame_period_s)
            if repeated:  # a robot that does not hold the request: ask again a little later
                await asyncio.sleep(period / 4)
            headers = {"If-None-Match": self._etag} if self._etag else None
            try:
                fetched = await link.fetch(STILL, headers)
            except FetchError as err:
                await unreachable(self.state, self.signal, offline_words(err, link.host))
                await self._sleep(delay)
                delay = min(RECONNECT_MAX_S, max(0.05, delay * 2))
                continue
            except ProtocolError as err:
                malformed(self.state, err)
                repeated = True
                continue
            if link is not self.owner.link:
                continue  # the URL changed while this was in flight
            delay = self.backoff_s
            repeated = await self._received(fetched, pacer)

    async def _received(self, fetched: Fetched, pacer: Pacer) -> bool:
        """Take one still's reply; whether it repeated the newest frame."""
        state, reply = self.state, fetched.reply
        now = time.monotonic()
        state.heard(now)
        if reply.status != 200:
            await robot_says(
                state,
                self.signal,
                f"the robot answered {reply.status}: {body_text(reply.body, reply.reason)}",
            )
            await self._sleep(retry_after_s(reply) or state.frame_period_s)
            return False
        if state.problem is not None:
            await robot_says(state, self.signal, None)
        pacer.observe(reply)
        if pacer.frame_period_s:
            state.frame_rate_hz = round(1.0 / max(MIN_PERIOD_S, pacer.frame_period_s), 2)
        self._etag = reply.header("ETag")
        tick = tick_count(reply)
        if tick is None:
            malformed(state, ProtocolError(f"{STILL.name}: no TickCount in the Server header"))
            return True
        order, stamp = self.order.see(tick, reply.header(ROBOT_HEADER))
        if not order.fresh:
            state.counters["repeats" if order is Order.REPEAT else "late"] += 1
            return True
        if order is Order.RESTART:
            state.counters["restarts"] += 1
        self.take(FetchedReply(fetched, order, stamp, now, time.time()))
        return False

    async def _sleep(self, seconds: float) -> None:
        """Sleep, or less when woken."""
        self._wake.clear()
        try:
            async with asyncio.timeout(seconds):
                await self._wake.wait()
        except TimeoutError:
            pass


class Heartbeat:
    """``/status.json`` every :data:`HEARTBEAT_S`: reachability, identity, rates, settings."""

    def __init__(
        self,
        owner: Link,
        state: SessionState,
        order: FrameOrder,
        signal: ChangeSignal,
        on_restart: Callable[[], None],
    ) -> None:
        self.owner = owner
        self.state = state
        self.order = order
        self.signal = signal
        self.on_restart = on_restart
        self._wake = asyncio.Event()

    def wake(self) -> None:
        """Read the status now (a new URL)."""
        self._wake.set()

    async def run(self) -> None:
        """Until the session closes."""
        while not self.owner.closing:
            link = self.owner.link
            if link is not None:
                await self.beat(link)
            self._wake.clear()
            try:
                async with asyncio.timeout(HEARTBEAT_S):
                    await self._wake.wait()
            except TimeoutError:
                pass

    async def beat(self, link: RobotLink) -> None:
        """Read ``/status.json`` once."""
        state = self.state
        try:
            status, robot = await link.status()
        except Unpublished:
            state.heard()
            return
        except ProtocolError as err:  # kept: the status of before (settings do not change)
            state.heard()
            if state.fail("document", str(err)):
                logger.warning("%s", err)
            await self.signal.bump()
            return
        except DOCUMENT_ERRORS as err:
            if link is self.owner.link:
                await unreachable(state, self.signal, offline_words(err, link.host))
            return
        if link is not self.owner.link:
            return
        state.heard()
        state.robot_status = status
        for problem in status.problems:
            if state.fail("document", problem):
                logger.warning("%s", problem)
        if robot is not None and self.order.see_robot(robot):
            state.counters["restarts"] += 1
            self.on_restart()
        await self.signal.bump()


class SafetyWatch:
    """``/safety.json`` while :attr:`wanted`, every :data:`SAFETY_EVERY_S` and after moves."""

    def __init__(
        self, owner: Link, state: SessionState, signal: ChangeSignal, wanted: Callable[[], bool]
    ) -> None:
        self.owner = owner
        self.state = state
        self.signal = signal
        self.wanted = wanted
        self._wake = asyncio.Event()

    def wake(self) -> None:
        """Read the verdicts now (after a move, or a page opened)."""
        self._wake.set()

    async def run(self) -> None:
        """Until the session closes."""
        pause = SAFETY_EVERY_S
        while not self.owner.closing:
            link = self.owner.link
            if link is not None and self.wanted():
                pause = await self._read(link)
            self._wake.clear()
            try:
                async with asyncio.timeout(pause if self.wanted() else None):
                    await self._wake.wait()
            except TimeoutError:
                pass

    async def _read(self, link: RobotLink) -> float:
        """Read once; the pause before the next read."""
        state = self.state
        try:
            view = await link.safety()
        except Unpublished as err:
            state.safety, state.safety_problem = None, str(err)
            await self.signal.bump()
            return UNPUBLISHED_RETRY_S
        except ProtocolError as err:
            state.safety, state.safety_problem = None, str(err)
            if state.fail("document", str(err)):
                logger.warning("%s", err)
            await self.signal.bump()
            return SAFETY_EVERY_S
        except DOCUMENT_ERRORS:
            state.safety = None
            state.safety_problem = "the robot did not answer /safety.json"
            return SAFETY_EVERY_S
        if link is self.owner.link:
            state.safety, state.safety_at, state.safety_problem = view, time.monotonic(), None
            for problem in view.problems:
                if state.fail("document", problem):
                    logger.warning("%s", problem)
            await self.signal.bump()
        return SAFETY_EVERY_S


def offline_words(err: BaseException, host: str) -> str:
    """Why the robot at ``host`` did not answer, in the operator's words (no library text)."""
    cause = err.__cause__ if isinstance(err, FetchError) and err.__cause__ else err
    if isinstance(cause, TimeoutError | aiohttp.ServerTimeoutError):
        return f"no answer from {host} in time"
    if isinstance(cause, aiohttp.ClientConnectorDNSError):
        return f"the name {host.rsplit(':', 1)[0]} does not resolve"
    if isinstance(cause, aiohttp.ClientConnectorError):
        refused = isinstance(cause.os_error, ConnectionRefusedError) or cause.os_error.errno == 111
        return f"nothing listens at {host}" if refused else f"cannot reach {host}"
    if isinstance(cause, aiohttp.ServerDisconnectedError | ConnectionResetError):
        return f"{host} closed the connection"
    if isinstance(cause, OSError) and cause.strerror:
        return f"cannot reach {host}: {cause.strerror.lower()}"
    return f"cannot reach {host}"


async def unreachable(state: SessionState, signal: ChangeSignal, problem: str) -> None:
    """The robot did not answer: offline until it does."""
    state.lost(problem)
    await signal.bump()


async def robot_says(state: SessionState, signal: ChangeSignal, problem: str | None) -> None:
    """The robot answered without a frame (``problem``), or with one again (``None``)."""
    if state.problem != problem:
        state.problem = problem
        await signal.bump()


def malformed(state: SessionState, err: Exception) -> None:
    """Count and log a reply that cannot be read (it is skipped)."""
    state.counters["malformed"] += 1
    logger.warning("malformed reply skipped: %s", err)
