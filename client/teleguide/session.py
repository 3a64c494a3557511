"""The robot side of the console: one fetch loop, one fusion per camera frame, the moves.

A still loop asks for ``datilaserandimg.jpg`` at the robot's frame rate and drops repeats
(same TickCount); moves are forwarded one at a time, spaced within the robot's move rate,
with the thesis's request and ``X-Morduc-Token``. Every reply goes to one fusion worker
(moves first; a still waiting for it is replaced by a newer one), whose frame every open page
shares. An unreachable robot is retried with back-off and reported once.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from client.camera import choose_registration
from client.config import UsageError
from client.fetch import Fetched, HttpFetcher, camera_for
from client.output import FrameWriter
from client.pacing import DEFAULT_MOVE_RATE_HZ, Pacer, RepeatFilter, retry_after_s, tick_count
from client.pipeline import process_reply
from client.plan import FetchError, RetryPolicy
from client.rosbag import DriveBag
from client.teleguide.options import TeleguideConfig
from client.teleguide.telemetry import RateMeter, frame_telemetry, motion_banner
from protocol.camera import StereoHeadModel
from protocol.errors import ProtocolError
from protocol.headers import TICK_WRAP
from protocol.names import MOTION_HEADER
from protocol.resources import Extension, Move, Resource, Service

logger = logging.getLogger(__name__)

STILL = Resource(Service.DATILASERANDIMG, None, Extension.JPG)
DEFAULT_FRAME_RATE_HZ = 30.0
MOVE_RATE_MARGIN = 1.05
"""Moves are spaced a little wider than the robot's rate, so its bucket never runs dry."""
MAX_MOVE_WAIT_S = 1.0
"""A move that would wait longer than this for its turn is refused instead (never queued up)."""
FUSION_WORKERS = 2
"""Frames fused at once (OpenCV releases the GIL): a frame is published only if newer."""
RECONNECT_MAX_S = 2.0
RATES_EVERY_S = 5.0
"""How often the robot's frame and move rates are read again from ``/status.json``."""


def _newer(tick: int, than: int) -> bool:
    """Whether TickCount ``tick`` is after ``than`` (32-bit, wrapping)."""
    return 0 < (tick - than) % TICK_WRAP < TICK_WRAP // 2


class RobotFetcher(HttpFetcher):
    """:class:`HttpFetcher` without retries (the console retries, a move is never sent
    twice), reading ``/status.json`` too."""

    def __init__(self, config: TeleguideConfig) -> None:
        policy = RetryPolicy(retries=0, timeout_s=config.timeout)
        super().__init__(config.url or "", policy, config.token)

    async def status(self) -> dict[str, Any]:
        """The robot's ``/status.json`` (``{}`` when it has none)."""
        if self._session is None:
            return {}
        url = self.base_url.with_path("/status.json")
        try:
            async with asyncio.timeout(self.policy.timeout_s):
                async with self._session.get(url) as response:
                    if response.status != 200:
                        return {}
                    body = await response.json(content_type=None)
        except (OSError, TimeoutError, ValueError) as err:
            logger.debug("no /status.json: %s", err)
            return {}
        return body if isinstance(body, dict) else {}


@dataclass(frozen=True, slots=True)
class LiveFrame:
    """One fused frame as every page gets it."""

    seq: int
    jpeg: bytes
    telemetry: dict[str, Any]
    record: dict[str, Any]
    """The frame's frames.jsonl record (as ``run`` writes it)."""


@dataclass(frozen=True, slots=True)
class MoveResult:
    """What became of a move: the page's status, a text, and the wait the robot asked for."""

    status: int
    text: str
    motion: str | None = None
    retry_after_s: float | None = None
    round_trip_ms: float | None = None


@dataclass(slots=True)
class _Pending:
    fetched: Fetched
    cause: str | None
    move: Move | None


@dataclass
class SessionState:
    """What the pages see besides the frame: reachability, the last move, rates."""

    reachable: bool | None = None
    problem: str | None = None
    motion: str | None = None
    banner: str | None = None
    last_move: dict[str, Any] | None = None
    round_trip_ms: float | None = None
    frame_rate_hz: float = DEFAULT_FRAME_RATE_HZ
    move_rate_hz: float = DEFAULT_MOVE_RATE_HZ
    counters: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(
            ("fused", "repeats", "dropped", "malformed", "moves", "refused", "rate_limited"), 0
        )
    )


class RobotSession:
    """The console's link to one robot: fetch loop, fusion worker, moves, shared frame."""

    def __init__(
        self,
        config: TeleguideConfig,
        writer: FrameWriter | None = None,
        notice: Callable[[str], None] | None = None,
        bag: DriveBag | None = None,
    ) -> None:
        self.config = config
        self.writer = writer
        self.notice = notice or (lambda text: logger.warning("%s", text))
        self.state = SessionState()
        self.latest: LiveFrame | None = None
        self.changed = asyncio.Condition()
        self.fps = RateMeter()
        self._version = 0
        self._fetcher: RobotFetcher | None = None
        self._moves: list[_Pending] = []
        self._still: _Pending | None = None
        self._work = asyncio.Event()
        self._move_lock = asyncio.Lock()
        self._publish_lock = asyncio.Lock()
        self._next_move_at = 0.0
        self._moves_blocked_until = 0.0
        self._last_tick: int | None = None
        """TickCount of the frame fused last."""
        self._newest_tick: int | None = None
        """TickCount of the newest frame handed to the fusion worker."""
        self._tasks: list[asyncio.Task[None]] = []
        self._closing = False
        self.camera: StereoHeadModel | None = None
        """The head's camera model for ``camera`` registration, once the robot gave it."""
        self.registration = "not known yet"
        self.bag = bag

    @property
    def version(self) -> int:
        """Bumped on every new frame or state change; pages wait for it to move."""
        return self._version

    @property
    def repeat_hz(self) -> float:
        """How often a held key repeats: ``--repeat-hz``, never above the robot's move rate."""
        return min(self.config.repeat_hz, self.state.move_rate_hz / MOVE_RATE_MARGIN)

    async def start(self) -> None:
        """Open the link and start the still loop and the fusion worker."""
        self._fetcher = await RobotFetcher(self.config).__aenter__()
        self._tasks = [
            asyncio.create_task(self._still_loop(), name="teleguide-stills"),
            *(
                asyncio.create_task(self._fuse_loop(), name=f"teleguide-fusion-{index}")
                for index in range(FUSION_WORKERS)
            ),
        ]

    async def stop(self) -> None:
        """Stop the loops and close the link; idempotent."""
        self._closing = True
        self._work.set()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []
        if self._fetcher is not None:
            await self._fetcher.close()
            self._fetcher = None
        await self._changed()

    async def wait_change(self, seen: int, timeout: float = 10.0) -> int:
        """Wait until :attr:`version` passes ``seen`` (or ``timeout``); the version now."""
        async with self.changed:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(
                    self.changed.wait_for(lambda: self._version != seen or self._closing), timeout
                )
        return self._version

    @property
    def closing(self) -> bool:
        """Whether :meth:`stop` was called."""
        return self._closing

    def status(self) -> dict[str, Any]:
        """The session's state for the pages (JSON-ready)."""
        state = self.state
        fusion = self.config.fusion
        return {
            "reachable": state.reachable,
            "problem": state.problem,
            "robot": self.config.url,
            "motion": state.motion,
            "banner": state.banner,
            "last_move": state.last_move,
            "round_trip_ms": state.round_trip_ms,
            "fused_fps": round(self.fps.rate(), 1),
            "frame_rate_hz": state.frame_rate_hz,
            "move_rate_hz": state.move_rate_hz,
            "repeat_hz": round(self.repeat_hz, 2),
            "mode": fusion.mode.value,
            "registration": self.registration,
            "eye": fusion.eye.value,
            "recording": str(self.writer.out_dir) if self.writer is not None else None,
            "counters": dict(state.counters),
        }

    async def reconfigure(self, config: TeleguideConfig) -> None:
        """Use ``config`` from the next frame on; a new robot URL or token reconnects."""
        old = self.config
        self.config = config
        link = ("url", "token", "timeout")
        if any(getattr(old, name) != getattr(config, name) for name in link) and self._tasks:
            stale, self._fetcher = self._fetcher, await RobotFetcher(config).__aenter__()
            self._last_tick = self._newest_tick = None
            if stale is not None:  # after its requests in flight are answered
                self._tasks.append(asyncio.create_task(self._close_later(stale, old.timeout)))
        await self._changed()

    async def move(self, move: Move, cause: str | None) -> MoveResult:
        """Forward one move to the robot, within its move rate; its frame is fused next."""
        async with self._move_lock:
            now = time.monotonic()
            if now < self._moves_blocked_until:
                wait = self._moves_blocked_until - now
                self.state.counters["rate_limited"] += 1
                return MoveResult(429, f"the robot asked to wait {wait:.1f} s", None, wait)
            wait = self._next_move_at - now
            if wait > MAX_MOVE_WAIT_S:
                return MoveResult(
                    429, "moves are coming faster than the robot takes them", None, wait
                )
            if wait > 0:
                await asyncio.sleep(wait)
            self._next_move_at = time.monotonic() + MOVE_RATE_MARGIN / self.state.move_rate_hz
            return await self._forward(move, cause)

    async def _forward(self, move: Move, cause: str | None) -> MoveResult:
        fetcher = self._fetcher
        if fetcher is None:
            return MoveResult(503, "the console is not connected to a robot")
        resource = Resource(Service.DATILASERANDIMG, move, Extension.JPG)
        try:
            fetched = await fetcher.fetch(resource)
        except FetchError as err:
            await self._unreachable(str(err))
            return MoveResult(502, f"robot unreachable: {err}")
        except ProtocolError as err:
            self.state.counters["malformed"] += 1
            return MoveResult(502, f"the robot's reply is malformed: {err}")
        await self._reachable()
        reply = fetched.reply
        round_trip = round(fetched.elapsed_s * 1000.0, 1)
        self.state.round_trip_ms = round_trip
        if reply.status == 429:
            wait = retry_after_s(reply) or 1.0
            self._moves_blocked_until = time.monotonic() + wait
            self.state.counters["rate_limited"] += 1
            await self._changed()
            return MoveResult(429, _body_text(reply.body, "too many moves"), None, wait, round_trip)
        if reply.status != 200:
            await self._changed()
            text = f"the robot answered {reply.status}: {_body_text(reply.body, reply.reason)}"
            return MoveResult(403 if reply.status == 403 else 502, text, None, None, round_trip)
        motion = reply.header(MOTION_HEADER) or "ok"
        state = self.state
        state.counters["moves"] += 1
        if motion != "ok":
            state.counters["refused"] += 1
        state.motion = motion
        state.banner = motion_banner(motion)
        state.last_move = {"move": move.value, "cause": cause, "motion": motion}
        tick = tick_count(fetched.reply)
        if tick is not None and (self._newest_tick is None or _newer(tick, self._newest_tick)):
            self._newest_tick = tick
        self._moves.append(_Pending(fetched, cause, move))
        self._work.set()
        await self._changed()
        return MoveResult(200, motion, motion, None, round_trip)

    async def _still_loop(self) -> None:
        delay = self.config.backoff
        rates_read = -math.inf
        pacer = Pacer()
        repeats = RepeatFilter()
        repeated = False
        while not self._closing:
            fetcher = self._fetcher
            if fetcher is None:
                return
            if self.state.reachable is False or time.monotonic() - rates_read > RATES_EVERY_S:
                await self._read_rates(fetcher)
                rates_read = time.monotonic()
            period = pacer.frame_period_s or 1.0 / DEFAULT_FRAME_RATE_HZ
            if repeated:  # the camera's next frame is due any moment: ask again soon
                await asyncio.sleep(period / 4)
            else:
                await pacer.wait(STILL)
            repeated = False
            try:
                fetched = await fetcher.fetch(STILL)
            except FetchError as err:
                await self._unreachable(str(err))
                await asyncio.sleep(delay)
                delay = min(RECONNECT_MAX_S, max(0.05, delay * 2))
                continue
            except ProtocolError as err:
                self._malformed(err)
                continue
            delay = self.config.backoff
            await self._reachable()
            reply = fetched.reply
            if reply.status != 200:
                await self._robot_says(
                    f"the robot answered {reply.status}: " + _body_text(reply.body, reply.reason)
                )
                await asyncio.sleep(retry_after_s(reply) or period)
                continue
            if self.state.problem is not None:
                await self._robot_says(None)
            pacer.observe(reply)
            if pacer.frame_period_s:
                self.state.frame_rate_hz = round(1.0 / pacer.frame_period_s, 2)
            if repeats.is_repeat(STILL, reply):
                self.state.counters["repeats"] += 1
                repeated = True
                continue
            repeats.use(STILL, reply)
            tick = tick_count(reply)
            if (
                tick is not None
                and self._newest_tick is not None
                and not _newer(tick, self._newest_tick)
            ):
                continue  # older than a move's frame already on its way
            self._newest_tick = tick
            if self._still is not None:
                self.state.counters["dropped"] += 1  # the fusion is behind the camera
            self._still = _Pending(fetched, None, None)
            self._work.set()

    def _repeat(self, fetched: Fetched, than: int | None) -> bool:
        """Whether ``fetched`` is the frame of TickCount ``than`` or an older one."""
        tick = tick_count(fetched.reply)
        if tick is None or than is None:
            return False
        return not _newer(tick, than)

    async def _read_rates(self, fetcher: RobotFetcher) -> None:
        status = await fetcher.status()
        settings = status.get("settings") if isinstance(status.get("settings"), dict) else {}
        move_rate = settings.get("move_rate") if isinstance(settings, dict) else None
        if isinstance(move_rate, int | float) and move_rate > 0:
            self.state.move_rate_hz = float(move_rate)

    async def _fuse_loop(self) -> None:
        while not self._closing:
            await self._work.wait()
            self._work.clear()
            while (pending := self._take()) is not None:
                await self._fuse(pending)

    def _take(self) -> _Pending | None:
        if self._moves:
            return self._moves.pop(0)
        pending, self._still = self._still, None
        if pending is not None and self._repeat(pending.fetched, self._last_tick):
            self.state.counters["dropped"] += 1  # a move's newer frame was fused meanwhile
            return None
        return pending

    async def _fuse(self, pending: _Pending) -> None:
        config = self.config
        fetched = pending.fetched
        reply = fetched.reply
        reused = (
            self.latest is not None
            and pending.move is not None
            and self._repeat(fetched, self._last_tick)
        )
        try:
            if reused and self.latest is not None:
                jpeg = self.latest.jpeg  # a refused move answers with the frame already fused
                telemetry = dict(self.latest.telemetry)
                record = {**self.latest.record, "resource": fetched.resource.name}
                telemetry["resource"] = fetched.resource.name
            else:
                frame = await asyncio.to_thread(
                    functools.partial(
                        process_reply, max_pixels=config.max_pixels, camera=self.camera
                    ),
                    reply,
                    fetched.resource,
                    config.fusion,
                    config.jpeg_quality,
                    fetched.elapsed_s,
                )
                jpeg, record = frame.jpeg, frame.record
                telemetry = frame_telemetry(reply, frame, config.fusion)
        except ProtocolError as err:
            self._malformed(err)
            return
        if pending.move is None and self.config.fusion is not config.fusion:
            self.state.counters["dropped"] += 1  # fused with the options just replaced
            self._newest_tick = self._last_tick  # so that this camera frame is taken again
            return
        async with self._publish_lock:
            tick = tick_count(fetched.reply)
            newer = not self._repeat(fetched, self._last_tick)
            if pending.move is None and not newer:
                self.state.counters["dropped"] += 1  # another worker published a newer frame
                return
            if tick is not None and newer:  # a move's frame is always published and written
                self._last_tick = tick
            cause = {
                "cause": pending.cause,
                "move": pending.move.value if pending.move else None,
                "motion": reply.header(MOTION_HEADER),
            }
            if self.writer is not None:
                await asyncio.to_thread(self.writer.write, jpeg, {**record, **cause})
            if self.bag is not None:
                await asyncio.to_thread(
                    self.bag.add_reply,
                    reply,
                    fetched.resource,
                    received_wall_s=time.time(),
                    augmented_jpeg=jpeg,
                )
            self.state.counters["fused"] += 1
            if not reused:
                self.fps.tick()
            telemetry.update(cause)
            self.latest = LiveFrame(self._version + 1, jpeg, telemetry, record)
            await self._changed()

    def _malformed(self, err: Exception) -> None:
        self.state.counters["malformed"] += 1
        logger.warning("malformed reply skipped: %s", err)

    async def _unreachable(self, problem: str) -> None:
        if self.state.reachable is not False:
            self.notice(f"robot unreachable ({problem}); reconnecting")
        self.state.reachable = False
        self.state.problem = f"robot unreachable: {problem}"
        await self._changed()

    async def _reachable(self) -> None:
        if self.state.reachable is False:
            self.notice(f"robot {self.config.url} answers again")
        if self.state.reachable is not True:
            self.state.reachable = True
            self.state.problem = None
            await self._learn_camera()
            await self._changed()

    async def _learn_camera(self) -> None:
        """Ask the robot for its camera model (``--camera-model FILE`` instead when given)."""
        if self.camera is not None or self._fetcher is None:
            return
        config = self.config
        known = await camera_for(
            config.fusion, config.camera_model, self._fetcher.base_url, config.retry_policy
        )
        self.camera = known.model
        if self.bag is not None:
            self.bag.camera = known.model
        try:
            _, said = choose_registration(config.fusion, known, "teleguide")
        except UsageError as err:
            said = f"registration thesis: {err}"
        self.registration = said.removeprefix("morduc-client teleguide: ")
        self.notice(self.registration)

    async def _robot_says(self, problem: str | None) -> None:
        if self.state.problem != problem:
            self.state.problem = problem
            await self._changed()

    async def _close_later(self, fetcher: RobotFetcher, after_s: float) -> None:
        await asyncio.sleep(after_s)
        await fetcher.close()

    async def _changed(self) -> None:
        self._version += 1
        async with self.changed:
            self.changed.notify_all()


def _body_text(body: bytes, fallback: str) -> str:
    text = body[:300].decode("utf-8", "replace").strip()
    return text.splitlines()[0] if text else fallback
