"""The aiohttp application: Morduc resources -> handlers -> protocol-built replies.

Routes: every ``/<service>[.<move>].<ext>`` resource (GET, and HEAD where it names no move:
HEAD is safe, so a move answers it 405), ``/scan.json``, ``/stream.mjpg``, ``/camera.json``,
``/status.json`` and ``/``. Anything else is a 404 with a text body naming the problem and
the valid forms; other methods are 405. The robot and its sources live on the app under
typed keys: :mod:`server.wiring` opens the robot in ``cleanup_ctx``, and ``Robot.close()``
closes it.
"""

from __future__ import annotations

import asyncio
import functools
import html
import logging
import secrets
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping
from dataclasses import dataclass, field

from aiohttp import web
from multidict import CIMultiDict, CIMultiDictProxy

from protocol import mjpeg
from protocol.camera import CAMERA_MODEL_PATH, StereoHeadModel, build_camera_model
from protocol.drive import DRIVE_MODEL_PATH, build_drive_model
from protocol.errors import ResourceError
from protocol.frames import LASER_FRAME, STEREO_SCAN_FRAME
from protocol.headers import build_data_header
from protocol.laserscan import LaserScan, ScanHeader, to_json
from protocol.names import (
    LASER_AGE_HEADER,
    LASER_STALE_HEADER,
    MOTION_HEADER,
    RESOURCE_HEADER,
    ROBOT_HEADER,
    STEREO_LASER_HEADER,
)
from protocol.reply import morduc_headers
from protocol.resources import (
    VALID_FORMS,
    Extension,
    Move,
    Resource,
    Service,
    all_resources,
    parse_path,
)
from server.access import MoveAccess
from server.cache import frame_headers, snapshot_for
from server.config import ServerSettings
from server.counters import Counters
from server.head import no_model_reason
from server.listen import CONNECTIONS
from server.robot import Robot, RobotStoppedError, Snapshot, UnavailableError
from server.safety import MotionGate, MotionVerdict
from server.status import status_document
from server.status import to_json as status_to_json
from server.views import SERVICE_VIEWS, VIEW_NAMES, View

log = logging.getLogger(__name__)


@dataclass
class ServerState:
    """What the handlers share: the robot, the motion gate, counters, open streams."""

    settings: ServerSettings
    robot: Robot
    access: MoveAccess
    gate: MotionGate
    counters: Counters = field(default_factory=Counters)
    streams: set[web.StreamResponse] = field(default_factory=set)
    started: float = field(default_factory=time.monotonic)
    camera_model: StereoHeadModel | None = None
    run: str | None = None
    """This run of the server, drawn at start-up: every reply names it (``X-Morduc-Robot``),
    so a client tells a restarted robot from a late reply. ``None`` under ``--clock steps``,
    whose replies are the same bytes on every run (a client goes by TickCount there)."""


STATE = web.AppKey("state", ServerState)
RobotFactory = Callable[[ServerSettings], Awaitable[Robot]]


def run_header(state: ServerState) -> dict[str, str]:
    """``X-Morduc-Robot`` naming this run, where the server names one."""
    return {} if state.run is None else {ROBOT_HEADER: state.run}


def text(status: int, body: str, **headers: str) -> web.Response:
    """A short text/plain reply."""
    return web.Response(
        status=status, text=body.rstrip("\n") + "\n", content_type="text/plain", headers=headers
    )


KEPT_ERROR_HEADERS = ("allow", "retry-after")
"""The headers of a raised HTTP error that its text reply keeps."""
Handler = Callable[[web.Request, ServerState], Awaitable[web.StreamResponse]]


def answered(
    handler: Handler, app: web.Application
) -> Callable[[web.Request], Awaitable[web.StreamResponse]]:
    """``handler`` given the state of ``app``'s server, the request counted, and every error it
    raises answered in text/plain naming the problem; never a traceback."""

    @functools.wraps(handler)
    async def answer(request: web.Request) -> web.StreamResponse:
        state = app[STATE]
        state.counters.count("requests")
        response: web.StreamResponse
        try:
            response = await handler(request, state)
        except web.HTTPNotFound:
            state.counters.count("404")
            response = text(404, f"no such resource {request.path!r}; {VALID_FORMS}")
        except web.HTTPMethodNotAllowed as err:
            state.counters.count("405")
            allowed = ", ".join(sorted(err.allowed_methods))
            response = text(
                405, f"method {request.method} not allowed here; use {allowed}", Allow=allowed
            )
        except web.HTTPException as err:
            if err.status < 400:
                raise
            state.counters.count(str(err.status))
            response = text(
                err.status,
                err.text or err.reason,
                **{k: v for k, v in err.headers.items() if k.lower() in KEPT_ERROR_HEADERS},
            )
        except (RobotStoppedError, ConnectionResetError):
            response = text(503, "the robot server is shutting down")
        except asyncio.CancelledError:
            raise
        except Exception:
            state.counters.count("500")
            log.exception("internal error answering %s %s", request.method, request.path)
            response = text(500, "internal server error (logged on the server)")
        if state.run is not None and not response.prepared:  # a stream named it already
            response.headers[ROBOT_HEADER] = state.run
        return response

    return answer


async def unrouted(request: web.Request, state: ServerState) -> web.StreamResponse:
    """What no route takes (the last route, any method, any path): 405 naming the methods
    where another route serves the path to them, else 404."""
    allowed: set[str] = set()
    for resource in request.app.router.resources():
        if resource is not request.match_info.route.resource:
            allowed |= (await resource.resolve(request))[1]
    if allowed:
        raise web.HTTPMethodNotAllowed(request.method, allowed)
    raise web.HTTPNotFound()


@functools.lru_cache(maxsize=512)
def _parse_cached(path: str) -> Resource:
    return parse_path(path)


async def morduc_resource(request: web.Request, state: ServerState) -> web.StreamResponse:
    """A Morduc service, with its move applied first when it names one."""
    try:
        resource = _parse_cached(request.path)
    except ResourceError as err:
        state.counters.count("404")
        return text(404, str(err))
    robot = state.robot
    verdict: MotionVerdict | None = None
    if resource.move is not None and request.method != "GET":  # HEAD must not move
        raise web.HTTPMethodNotAllowed(request.method, ["GET"])
    try:
        if resource.move is not None:
            snapshot, verdict = await move(request, state, resource.move)
        else:
            snapshot = await snapshot_for(request, robot, 1.0 / state.settings.fps)
        cached = snapshot.replies.get(resource.name)
        if cached is None:
            cached = snapshot.replies[resource.name] = await _build_reply(state, resource, snapshot)
    except UnavailableError as err:
        state.counters.count("503")
        return text(503, f"{resource.name}: {err}", **{"Retry-After": "1"})
    return reply(state, cached, verdict)


async def move(
    request: web.Request, state: ServerState, move_: Move
) -> tuple[Snapshot, MotionVerdict]:
    """Apply one move if the client may and it is safe; the snapshot after it."""
    refusal = await state.access.authorise(request, move_)
    if refusal is not None:
        state.counters.count(str(refusal.status))
        raise refusal
    result = await state.robot.step(move_, state.gate)
    if not result.verdict.allowed:
        state.counters.count("moves_refused")
    return result.snapshot, result.verdict


def kept_reply(body: bytes, headers: Mapping[str, str]) -> tuple[bytes, Mapping[str, str]]:
    """A reply's body and headers as ``snapshot.replies`` keeps them: the headers made once
    into aiohttp's own multidict, which each reply copies without keying its names again (from
    a dict, that was a quarter of building a Response)."""
    return body, CIMultiDictProxy(CIMultiDict(headers))


class FrameResponse(web.Response):
    """A reply whose head is written before its body, and the body from its own bytes.

    aiohttp (from 3.12, on Python before 3.12.9) writes a ``web.Response`` as one ``bytes``
    joining its head and body, a copy of the frame that is many times slower where its
    destination lies just past its source modulo 4 KiB (bench/bench_frame_write.py). Kept for
    the figure that shows it: bench_server's req/s at 32 clients, which fell to about 0.6 of
    the bare handler's in a process whose frames landed there (docs/serving.md).
    """

    _send_headers_immediately = True  # aiohttp's own switch (3.12+): what StreamResponse does


FRAME_RESPONSE_FROM = 128 * 1024
"""Bodies of this many bytes or more (camera frames) are written apart from their head
(:class:`FrameResponse`); smaller ones are cheaper copied than sent alone, where
bench/bench_frame_write.py finds the two ways cross."""


def reply(
    state: ServerState, cached: tuple[bytes, Mapping[str, str]], verdict: MotionVerdict | None
) -> web.Response:
    """The Morduc reply from its snapshot's body and headers (built once per snapshot, in
    ``snapshot.replies``), with the move's verdict where it made one."""
    body, headers = cached
    if verdict is not None:
        headers = CIMultiDict(headers)
        headers[MOTION_HEADER] = verdict.header()
    state.counters.count("replies")
    if len(body) >= FRAME_RESPONSE_FROM:
        return FrameResponse(body=body, headers=headers)
    return web.Response(body=body, headers=headers)


async def _build_reply(
    state: ServerState, resource: Resource, snapshot: Snapshot
) -> tuple[bytes, Mapping[str, str]]:
    robot = state.robot
    parts = resource.parts
    laser = snapshot.stereo_laser if resource.service is Service.STEREOLASER else snapshot.laser
    if parts.laser_data and laser is None:
        if resource.service is Service.STEREOLASER:
            raise UnavailableError(
                "no stereo scan: start the server with --laser both (or stereo, fused)"
            )
        raise UnavailableError(snapshot.laser_error or "no laser scan yet")
    if resource.extension is Extension.TXT:
        assert laser is not None
        body = build_data_header(laser).encode("ascii")
    else:
        body = await robot.view_jpeg(snapshot, SERVICE_VIEWS[resource.service])
    headers = dict(morduc_headers(resource, snapshot.odometry(), laser))
    headers[RESOURCE_HEADER] = resource.name
    if parts.laser_data or parts.laser_map:
        if snapshot.laser_age_ms is not None:
            headers[LASER_AGE_HEADER] = str(round(snapshot.laser_age_ms))
        if snapshot.laser_stale:
            headers[LASER_STALE_HEADER] = "1"
    if snapshot.stereo_laser is not None and parts.laser_data:
        headers[STEREO_LASER_HEADER] = build_data_header(snapshot.stereo_laser)
    if resource.move is None:
        headers.update(frame_headers(snapshot))
    return kept_reply(body, headers)


async def scan_json(request: web.Request, state: ServerState) -> web.Response:
    """``/scan.json?source=laser|stereo``: sensor_msgs/LaserScan fields, metres and radians,
    each source in its own frame: the laser's 181 samples in ``laser``, the stereo scan in
    its own angle window in the left eye's ``camera_left`` (docs/protocol.md section 6)."""
    source = request.query.get("source", "laser")
    if source not in ("laser", "stereo"):
        return text(400, f"unknown scan source {source!r}; use source=laser or source=stereo")
    snapshot = await snapshot_for(request, state.robot, 1.0 / state.settings.fps)
    key = f"scan.json?source={source}"
    cached = snapshot.replies.get(key)
    if cached is None:
        scan: LaserScan | None
        measured = snapshot.taken  # the stereo scan is of its frame
        frame_id = STEREO_SCAN_FRAME if source == "stereo" else LASER_FRAME
        if source == "stereo":
            scan = snapshot.stereo_scan
            if scan is None:
                return text(
                    503,
                    "no stereo scan: start the server with --laser stereo, both or fused",
                    **{"Retry-After": "1"},
                )
        else:
            if snapshot.laser is None:
                return text(
                    503, snapshot.laser_error or "no laser scan yet", **{"Retry-After": "1"}
                )
            scan = LaserScan.from_laser_data(snapshot.laser)
            measured -= (snapshot.laser_age_ms or 0.0) / 1000.0
        header = ScanHeader(wall_time_ns(measured), frame_id)
        body = to_json(scan, header=header).encode("utf-8")
        cached = snapshot.replies[key] = kept_reply(body, frame_headers(snapshot))
    return web.Response(
        body=cached[0], headers=cached[1], content_type="application/json", charset="utf-8"
    )


async def stream_mjpg(request: web.Request, state: ServerState) -> web.StreamResponse:
    """``/stream.mjpg?view=...``: multipart/x-mixed-replace; slow viewers drop frames."""
    view = request.query.get("view", "stereo")
    if view not in VIEW_NAMES:
        return text(400, f"unknown view {view!r}; use one of {', '.join(VIEW_NAMES)}")
    chosen: View = view
    robot = state.robot
    first = await robot.wait_snapshot()
    await robot.view_jpeg(first, chosen)  # a 503 now rather than a broken stream
    response = web.StreamResponse(
        headers={
            "Content-Type": mjpeg.CONTENT_TYPE,
            "Cache-Control": "no-cache, no-store",
            "Pragma": "no-cache",
            **run_header(state),
        }
    )
    limit = state.settings.max_streams
    if len(state.streams) >= limit:  # no await since the check: the count stays true
        state.counters.count("streams_refused")
        return text(
            503,
            f"too many stream viewers (at most {limit}); try again later",
            **{"Retry-After": "5"},
        )
    state.streams.add(response)
    state.counters.count("streams")
    try:
        await response.prepare(request)
        await response.write(mjpeg.stream_start())
        seq: int | None = None
        while not robot.stopped:
            snapshot = await robot.wait_snapshot(after_seq=seq, timeout=30.0)
            seq = snapshot.seq
            try:
                jpeg = await robot.view_jpeg(snapshot, chosen)
            except UnavailableError:
                continue
            if robot.stopped:
                break
            await response.write(mjpeg.stream_part(jpeg))
            state.counters.count("stream_frames")
    except (RobotStoppedError, UnavailableError):
        pass
    except ConnectionError:  # the viewer left (a paused write says only "Connection lost")
        state.counters.count("streams_left")
    finally:
        state.streams.discard(response)
    return response


async def camera_json(request: web.Request, state: ServerState) -> web.Response:
    """``/camera.json``: the stereo head's intrinsics and mounting (404 when unknown)."""
    if state.camera_model is None:
        return text(404, no_model_reason(state.settings))
    return web.Response(
        text=build_camera_model(state.camera_model), content_type="application/json"
    )


async def drive_json(request: web.Request, state: ServerState) -> web.Response:
    """``/drive.json``: the base and its encoders (404 when the drive publishes none)."""
    model = state.robot.drive.drive_model()
    if model is None:
        return text(404, f"the drive {state.robot.drive.name} publishes no drive model")
    return web.Response(text=build_drive_model(model), content_type="application/json")


async def status_json(request: web.Request, state: ServerState) -> web.Response:
    """``/status.json``: sources, frame rate, laser age, counters (:mod:`server.status`)."""
    guard = request.app.get(CONNECTIONS)
    document = status_document(
        state.robot,
        state.settings,
        uptime_s=time.monotonic() - state.started,
        http=state.counters.values(),
        streams=len(state.streams),
        connections=guard.stats() if guard is not None else None,
        camera_model=state.camera_model,
    )
    return web.Response(text=status_to_json(document), content_type="application/json")


def wall_time_ns(monotonic_s: float) -> int:
    """The wall-clock time (ns since the epoch) of a ``time.monotonic()`` instant."""
    return time.time_ns() - round((time.monotonic() - monotonic_s) * 1e9)


INDEX_TEMPLATE = """<!doctype html>
<html><head><meta charset="utf-8"><title>Morduc robot server</title></head>
<body><h1>Morduc robot server</h1>
<p>Camera {camera}, {laser}. Moves: append .fow .bak .lft .rgh before the extension.</p>
<h2>Services</h2><ul>{services}</ul>
<h2>Beyond the thesis</h2><ul>{extras}</ul>
<p><img src="/stream.mjpg?view=stereo" alt="live stereo stream" width="640"></p>
</body></html>
"""


LASER_WORDS = {
    "primary": "laser {primary}",
    "stereo": "laser: the stereo scan",
    "both": "laser {primary} (the stereo scan beside it, in X-Stereo-Laser)",
    "fused": "laser {primary} and the stereo scan fused (the nearer per bearing)",
}
"""How the index page names the laser of each :class:`LaserRig` mode."""
NO_STEREO = "503 here: the server runs without a stereo scan (--laser stereo, both or fused)"
STEREO_ONLY = ("/stereolaser.txt", "/scan.json?source=stereo")


def _index_item(url: str, unavailable: dict[str, str]) -> str:
    why = unavailable.get(url)
    if why is not None:
        return f"<li>{html.escape(url)} <em>({html.escape(why)})</em></li>"
    return f'<li><a href="{html.escape(url)}">{html.escape(url)}</a></li>'


async def index(request: web.Request, state: ServerState) -> web.Response:
    """``/``: a short page linking every resource; those that would answer 503 in the
    running configuration are listed unlinked, with why."""
    robot = state.robot
    unavailable = {} if robot.laser.stereo is not None else dict.fromkeys(STEREO_ONLY, NO_STEREO)
    names = [r.name for r in all_resources() if r.move is None]
    services = "".join(_index_item(f"/{n}", unavailable) for n in names)
    extras = "".join(
        _index_item(u, unavailable)
        for u in (
            "/scan.json?source=laser",
            "/scan.json?source=stereo",
            *(f"/stream.mjpg?view={v}" for v in VIEW_NAMES),
            CAMERA_MODEL_PATH,
            DRIVE_MODEL_PATH,
            "/status.json",
        )
    )
    primary = robot.laser.primary.name if robot.laser.primary is not None else "none"
    laser = LASER_WORDS[robot.laser.mode].format(primary=primary)
    page = INDEX_TEMPLATE.format(
        camera=html.escape(robot.camera.name),
        laser=html.escape(laser),
        services=services,
        extras=extras,
    )
    return web.Response(text=page, content_type="text/html")


async def _clock_date(request: web.Request, response: web.StreamResponse) -> None:
    """The ``Date`` header of the robot's clock, where it tells one (``--clock steps``)."""
    date = request.app[STATE].robot.clock.http_date()
    if date is not None:
        response.headers["Date"] = date


async def _end_streams(app: web.Application) -> None:
    """Stop the robot: every stream's wait ends, and aiohttp closes each response."""
    await app[STATE].robot.stop()


ROUTES: tuple[tuple[str, Handler], ...] = (
    ("/{name}", morduc_resource),
    ("/", index),
    ("/status.json", status_json),
    ("/scan.json", scan_json),
    ("/stream.mjpg", stream_mjpg),
    (CAMERA_MODEL_PATH, camera_json),
    (DRIVE_MODEL_PATH, drive_json),
)
"""The GET (and HEAD) routes, in the order aiohttp tries them."""


def make_app(
    settings: ServerSettings, robot_factory: RobotFactory | None = None
) -> web.Application:
    """The aiohttp application for ``settings`` (sources opened in ``cleanup_ctx``); the
    options of its source specs are put in force first (:class:`SourceSpecError` if bad)."""
    from server.wiring import camera_model as open_camera_model
    from server.wiring import open_robot, settings_in_force

    settings = settings_in_force(settings)
    factory = robot_factory or open_robot
    app = web.Application()

    async def robot_ctx(app: web.Application) -> AsyncIterator[None]:
        robot = await factory(settings)
        try:
            camera_model = await asyncio.to_thread(open_camera_model, settings, robot.camera)
            await robot.start()
            app[STATE] = ServerState(
                settings=settings,
                robot=robot,
                access=MoveAccess(settings),
                gate=MotionGate(settings),
                camera_model=camera_model,
                run=secrets.token_hex(8) if settings.clock == "wall" else None,
            )
            yield
        finally:
            if not robot.stopped:
                await robot.stop()
            await asyncio.to_thread(robot.close)

    app.cleanup_ctx.append(robot_ctx)
    app.on_shutdown.append(_end_streams)
    if settings.clock != "wall":
        app.on_response_prepare.append(_clock_date)
    # The Morduc resources first: aiohttp tries the routes filed under "/" in the order they
    # were added, and "/{name}" (never "/" itself) is the one nearly every request takes.
    for path, handler in ROUTES:
        app.router.add_get(path, answered(handler, app))
    app.router.add_route("*", "/{path:.*}", answered(unrouted, app))
    return app
