"""The console's web side: the page, its WebSocket of frames and telemetry, its endpoints.

``/`` is the page (with a token of its own, :mod:`client.teleguide.pages`), ``/static/*`` its
script and style, ``/ws`` pushes every fused frame (a JSON message, then the JPEG) to every
open page, skipping frames a slow page cannot take and closing a page that takes none for
:data:`SEND_TIMEOUT_S`. ``/api/state``, ``/api/control``, ``/api/options`` and
``/api/config.toml`` answer the page only: a Host the console serves, the page's own Origin,
and a token it issued with the browser's cookie; anything else is a 403 with a text body.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import logging
import socket
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from aiohttp import WSMsgType, web

from client.teleguide.controls import CONTROLS, control_of, next_eye
from client.teleguide.options import OptionsError, apply_changes, form_fields, to_toml
from client.teleguide.pages import BROWSER_COOKIE, COOKIE_ATTRIBUTES, MINTING_SITES, PageTokens
from client.teleguide.report import page_json
from client.teleguide.session import RobotSession
from protocol.names import PAGE_TOKEN_HEADER
from protocol.resources import Move

logger = logging.getLogger(__name__)

MAX_BODY_BYTES = 16 * 1024
STATUS_EVERY_S = 0.25
"""A page hears the view's state at least this often (a stale view without new frames)."""
SEND_TIMEOUT_S = 10.0
"""A page that takes no frame for this long is closed (its place goes to another page)."""
STATIC_FILES = {
    "teleguide.js": "text/javascript",
    "teleguide.css": "text/css",
}
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' blob:; "
    "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain"})


@dataclass
class Console:
    """What the handlers share: the robot session, the issued page tokens, open sockets."""

    session: RobotSession
    host: str
    tokens: PageTokens
    sockets: set[web.WebSocketResponse] = field(default_factory=set)
    page: str = ""
    static: dict[str, bytes] = field(default_factory=dict)
    refused: int = 0
    """Requests refused as not coming from the console's own page."""

    def host_allowed(self, host_header: str) -> bool:
        """Whether a ``Host`` header names this console: an address, localhost or ``--host``.

        A name that resolves to the console by DNS rebinding is none of these, so a foreign
        site cannot reach the console under its own name.
        """
        name = _host_name(host_header)
        if name in LOOPBACK_NAMES or name == self.host.lower():
            return True
        try:
            ipaddress.ip_address(name)
        except ValueError:
            return False
        return True


CONSOLE = web.AppKey("console", Console)
Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


def _host_name(host_header: str) -> str:
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def refusal(request: web.Request, *, token: bool = True, origin: bool = True) -> str | None:
    """Why ``request`` did not come from the console's own page, or ``None`` if it did."""
    problem = _refusal(request, token=token, origin=origin)
    if problem is not None:
        request.app[CONSOLE].refused += 1
        logger.info("refused %s %s: %s", request.method, request.path, problem)
    return problem


def _refusal(request: web.Request, *, token: bool, origin: bool) -> str | None:
    console = request.app[CONSOLE]
    host = request.headers.get("Host", "")
    if not console.host_allowed(host):
        return f"this console does not answer to Host {host!r}"
    if origin:
        given = request.headers.get("Origin")
        if given != f"http://{host}":
            return f"only the console's own page may do this (Origin {given or 'missing'})"
        site = request.headers.get("Sec-Fetch-Site")
        if site is not None and site != "same-origin":
            return f"only the console's own page may do this (Sec-Fetch-Site {site})"
    if token:
        given_token = page_token(request)
        browser = console.tokens.browser_of(request.cookies.get(BROWSER_COOKIE))
        if not console.tokens.valid(given_token, browser):
            return "the page's token is missing or expired: reload the page"
    return None


def page_token(request: web.Request) -> str:
    """The page token a request carries (header, or ``?token=`` for the WebSocket)."""
    return request.headers.get(PAGE_TOKEN_HEADER) or request.query.get("token", "")


def _text(status: int, body: str, **headers: str) -> web.Response:
    return web.Response(status=status, text=body.rstrip("\n") + "\n", headers=headers)


def _json(body: Any, status: int = 200, **headers: str) -> web.Response:
    return web.Response(
        status=status,
        text=page_json(body),
        content_type="application/json",
        headers={"Cache-Control": "no-store", **headers},
    )


@web.middleware
async def plain_errors(request: web.Request, handler: Handler) -> web.StreamResponse:
    """Errors are a short text naming the problem, never a traceback."""
    try:
        return await handler(request)
    except web.HTTPException as err:
        if err.status >= 400:
            return _text(err.status, err.text or err.reason)
        raise
    except asyncio.CancelledError:
        raise
    except Exception:
        logger.exception("internal error answering %s %s", request.method, request.path)
        return _text(500, "internal error of the teleguide console (logged)")


async def page(request: web.Request) -> web.Response:
    """``/``: the console page, carrying a token of its own (minted only for a load of the
    console's own: see :mod:`client.teleguide.pages`)."""
    problem = refusal(request, token=False, origin=False)
    if problem is not None:
        return _text(403, problem)
    console = request.app[CONSOLE]
    site = request.headers.get("Sec-Fetch-Site")
    if site is not None and site not in MINTING_SITES:
        console.refused += 1
        if request.headers.get("Sec-Fetch-Dest") == "document":  # a link from elsewhere
            return web.Response(text=OPEN_HERE, content_type="text/html", headers=SECURITY_HEADERS)
        return _text(
            403, f"the console's page is not served to other sites (Sec-Fetch-Site {site})"
        )
    tokens = console.tokens
    browser = tokens.browser_of(request.cookies.get(BROWSER_COOKIE))
    cookie = None
    if browser is None:
        browser, cookie = tokens.new_browser()
    token = tokens.issue(browser)
    if token is None:
        return _text(
            503,
            f"{tokens.max_pages} pages of this console are open (--max-pages): close one "
            "and reload",
            **{"Retry-After": "5"},
        )
    body = console.page.replace("{{PAGE_TOKEN}}", token)
    response = web.Response(text=body, content_type="text/html", headers=SECURITY_HEADERS)
    if cookie is not None:
        response.headers["Set-Cookie"] = f"{BROWSER_COOKIE}={cookie}; {COOKIE_ATTRIBUTES}"
    return response


OPEN_HERE = """<!doctype html><meta charset="utf-8"><title>Morduc teleguide</title>
<p>This link to the teleguide console came from another site. <a href="/">Open the console</a>
(a page of the console's own: its move token is never given to another site).</p>
"""


async def static(request: web.Request) -> web.Response:
    """``/static/teleguide.js`` and ``/static/teleguide.css``."""
    name = request.match_info["name"]
    body = request.app[CONSOLE].static.get(name)
    if body is None:
        return _text(404, f"no such file {name!r}; the console serves {', '.join(STATIC_FILES)}")
    return web.Response(
        body=body, content_type=STATIC_FILES[name], headers={"Cache-Control": "no-cache"}
    )


async def frame_jpg(request: web.Request) -> web.Response:
    """``/frame.jpg``: the latest fused frame."""
    problem = refusal(request, token=False, origin=False)
    if problem is not None:
        return _text(403, problem)
    latest = request.app[CONSOLE].session.latest
    if latest is None:
        return _text(503, "no fused frame yet", **{"Retry-After": "1"})
    return web.Response(
        body=latest.jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store"}
    )


async def no_icon(request: web.Request) -> web.Response:
    """``/favicon.ico``: none (a browser asks for it)."""
    return web.Response(status=204)


def _state(console: Console) -> dict[str, Any]:
    session = console.session
    return {
        "controls": [control.to_dict() for control in CONTROLS],
        "options": form_fields(session.config),
        "status": session.status(),
        "refused_requests": console.refused,
    }


async def state(request: web.Request) -> web.Response:
    """``/api/state``: the controls, the options form and the session's state."""
    problem = refusal(request, origin=False)
    if problem is not None:
        return _text(403, problem)
    return _json(_state(request.app[CONSOLE]))


async def _body(request: web.Request) -> dict[str, Any]:
    if request.content_length is not None and request.content_length > MAX_BODY_BYTES:
        raise web.HTTPRequestEntityTooLarge(
            max_size=MAX_BODY_BYTES,
            actual_size=request.content_length,
            text=f"a request body of the console is at most {MAX_BODY_BYTES} bytes",
        )
    raw = await request.content.read(MAX_BODY_BYTES + 1)
    if len(raw) > MAX_BODY_BYTES:
        raise web.HTTPRequestEntityTooLarge(
            max_size=MAX_BODY_BYTES,
            actual_size=len(raw),
            text=f"a request body of the console is at most {MAX_BODY_BYTES} bytes",
        )
    try:
        body = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as err:
        raise web.HTTPBadRequest(text=f"the body is not JSON: {err}") from err
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(text="the body must be a JSON object")
    return body


async def control(request: web.Request) -> web.Response:
    """``POST /api/control {"control": "fow", "cause": "key ArrowUp"}``: press one control.

    A move is forwarded to the robot (429 with ``Retry-After`` when it must wait); a mode or
    the eye changes the fusion from the next frame on.
    """
    problem = refusal(request)
    if problem is not None:
        return _text(403, problem)
    body = await _body(request)
    console = request.app[CONSOLE]
    session = console.session
    try:
        pressed = control_of(str(body.get("control")))
    except KeyError as err:
        return _text(400, str(err.args[0]))
    cause = body.get("cause")
    cause_text = str(cause)[:60] if cause is not None else f"button {pressed.name}"
    if pressed.action == "move":
        result = await session.move(Move(pressed.value), cause_text)
        headers = {}
        if result.retry_after_s is not None:
            headers["Retry-After"] = str(max(1, round(result.retry_after_s + 0.49)))
        return _json(
            {
                "text": result.text,
                "motion": result.motion,
                "retry_after_s": result.retry_after_s,
                "round_trip_ms": result.round_trip_ms,
            },
            result.status,
            **headers,
        )
    fusion = session.config.fusion
    if pressed.action == "mode":
        changes = {"fusion.mode": pressed.value}
    elif pressed.action == "eye":
        changes = {"fusion.eye": next_eye(fusion.eye).value}
    else:  # stop: the page stops its repeat; nothing changes here
        return _json({"text": pressed.legend, "status": session.status()})
    await session.reconfigure(apply_changes(session.config, changes))
    return _json({"text": pressed.legend, "status": session.status()})


async def options(request: web.Request) -> web.Response:
    """``POST /api/options {"changes": {name: value}}``: all applied, or 422 naming each bad one."""
    problem = refusal(request)
    if problem is not None:
        return _text(403, problem)
    body = await _body(request)
    changes = body.get("changes")
    if not isinstance(changes, dict):
        return _text(400, 'expected {"changes": {"<option>": <value>, ...}}')
    session = request.app[CONSOLE].session
    try:
        config = apply_changes(session.config, changes)
    except OptionsError as err:
        return _json({"errors": err.errors}, 422)
    await session.reconfigure(config)
    return _json({"options": form_fields(config), "status": session.status()})


async def config_toml(request: web.Request) -> web.Response:
    """``/api/config.toml``: the options as the ``--config`` file that reads them back."""
    problem = refusal(request, origin=False)
    if problem is not None:
        return _text(403, problem)
    return web.Response(
        text=to_toml(request.app[CONSOLE].session.config),
        content_type="application/toml",
        headers={
            "Content-Disposition": 'attachment; filename="teleguide.toml"',
            "Cache-Control": "no-store",
        },
    )


async def websocket(request: web.Request) -> web.StreamResponse:
    """``/ws?token=...``: every fused frame and state change, newest first, to one page."""
    problem = refusal(request)
    if problem is not None:
        return _text(403, problem)
    console = request.app[CONSOLE]
    token = page_token(request)
    if len(console.sockets) >= console.tokens.max_pages or not console.tokens.open_socket(token):
        return _text(503, "this page (or the console) has all the connections it may have")
    try:
        # JPEGs do not deflate: no permessage-deflate (nor its send tasks left behind on close)
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=MAX_BODY_BYTES, compress=False)
        await ws.prepare(request)
        console.sockets.add(ws)
        with console.session.watching():
            sender = asyncio.create_task(_send_frames(console, ws, request))
            try:
                async for message in ws:
                    if message.type is WSMsgType.ERROR:
                        break
            finally:
                sender.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await sender
                console.sockets.discard(ws)
    finally:
        console.tokens.close_socket(token)
    return ws


async def _send_frames(console: Console, ws: web.WebSocketResponse, request: web.Request) -> None:
    session = console.session
    seen = -1
    sent_seq = 0
    with contextlib.suppress(ConnectionError, RuntimeError):
        while not ws.closed and not session.closing:
            seen = await session.wait_change(seen, timeout=STATUS_EVERY_S)
            latest = session.latest
            status = session.status()
            try:
                async with asyncio.timeout(SEND_TIMEOUT_S):
                    if latest is not None and latest.seq != sent_seq:
                        sent_seq = latest.seq
                        message = {
                            "type": "frame",
                            "seq": latest.seq,
                            "telemetry": latest.telemetry,
                            "status": status,
                        }
                        await ws.send_str(page_json(message))
                        await ws.send_bytes(latest.jpeg)
                    else:
                        await ws.send_str(page_json({"type": "status", "status": status}))
            except TimeoutError:
                logger.info("a page took no frame for %.0f s: closed", SEND_TIMEOUT_S)
                if request.transport is not None:
                    request.transport.abort()
                return


def _read_static() -> tuple[str, dict[str, bytes]]:
    folder = resources.files("client.teleguide") / "static"
    page_html = (folder / "index.html").read_text(encoding="utf-8")
    return page_html, {name: (folder / name).read_bytes() for name in STATIC_FILES}


def make_app(session: RobotSession, host: str = "127.0.0.1") -> web.Application:
    """The console's aiohttp application around a (started) robot session."""
    app = web.Application(middlewares=[plain_errors], client_max_size=MAX_BODY_BYTES)
    page_html, static_files = _read_static()
    app[CONSOLE] = Console(
        session=session,
        host=host,
        tokens=PageTokens(session.config.max_pages),
        page=page_html,
        static=static_files,
    )

    async def close_sockets(app: web.Application) -> None:
        for ws in list(app[CONSOLE].sockets):
            await ws.close(code=1001, message=b"the teleguide console is stopping")

    app.on_shutdown.append(close_sockets)
    app.router.add_get("/", page)
    app.router.add_get("/static/{name}", static)
    app.router.add_get("/frame.jpg", frame_jpg)
    app.router.add_get("/favicon.ico", no_icon)
    app.router.add_get("/ws", websocket)
    app.router.add_get("/api/state", state)
    app.router.add_get("/api/config.toml", config_toml)
    app.router.add_post("/api/control", control)
    app.router.add_post("/api/options", options)
    return app


async def serve(app: web.Application, host: str, port: int) -> tuple[web.AppRunner, int]:
    """Listen on ``host:port`` (0: any free port); the runner and the port listened on."""
    runner = web.AppRunner(app, handle_signals=False, shutdown_timeout=1.0)
    await runner.setup()
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    listener = socket.socket(family, socket.SOCK_STREAM)
    try:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((host, port))
    except OSError as err:
        listener.close()
        await runner.cleanup()
        raise OSError(err.errno, f"cannot listen on {host}:{port}: {err.strerror or err}") from err
    await web.SockSite(runner, listener).start()
    return runner, int(listener.getsockname()[1])
