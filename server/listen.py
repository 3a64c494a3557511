"""How the server takes connections: a cap, a request-head deadline, quiet at the fd limit.

aiohttp closes idle keep-alive connections (``keepalive_timeout``) but gives a connection
that never finishes its request head all the time it wants, and takes every connection
the kernel hands it. :class:`GuardedConnection` sits between the transport and aiohttp's
protocol: a connection beyond ``--max-connections`` is answered 503 and closed at once;
one that has not sent a whole request head ``--header-timeout-s`` after its first byte
(or after it opened, when it sends nothing) is closed, with a 408 if it had begun one (the
connections are looked at every quarter of the deadline, at most a second apart).
:class:`GuardedSite` listens with it, dual-stack for ``--host ::``.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import resource
import socket
import time
from typing import Any

from aiohttp import web
from aiohttp.http_exceptions import HttpProcessingError
from aiohttp.web_protocol import RequestHandler
from aiohttp.web_server import Server
from yarl import URL

from server.config import ServerSettings
from server.counters import Counters

log = logging.getLogger(__name__)

FD_RESERVE = 64
"""File descriptors kept for everything but connections (sources, pools, log files)."""


def plain_reply(status: str, body: str, *headers: str) -> bytes:
    """A whole ``Connection: close`` text reply, for a connection aiohttp never sees."""
    data = body.encode()
    head = [
        f"HTTP/1.1 {status}",
        "Content-Type: text/plain",
        *headers,
        "Connection: close",
        f"Content-Length: {len(data)}",
    ]
    return ("\r\n".join(head) + "\r\n\r\n").encode() + data


FULL_REPLY = plain_reply(
    "503 Service Unavailable", "too many connections to the robot server\n", "Retry-After: 1"
)
FD_LIMIT_ERRNOS = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})


def head_timeout_reply(seconds: float) -> bytes:
    """The 408 a connection gets that began a request head and did not finish it in time."""
    return plain_reply("408 Request Timeout", f"no whole request head within {seconds:g} s\n")


class ConnectionGuard:
    """The live connections of one server, its cap and its request-head deadline.

    The deadline is kept by one sweep over the live connections every quarter of it (while
    any is open), not by a timer per request: a keep-alive request costs a clock read.
    """

    def __init__(self, max_connections: int, header_timeout_s: float) -> None:
        self.max_connections = max_connections
        self.header_timeout_s = header_timeout_s
        self.live: set[GuardedConnection] = set()
        self.counters = Counters("refused_full", "head_timeouts")
        self._sweep: asyncio.TimerHandle | None = None

    def stats(self) -> dict[str, int]:
        """What ``/status.json`` shows of the connections."""
        return {"open": len(self.live), "max": self.max_connections, **self.counters.values()}

    @property
    def sweeping(self) -> bool:
        """Whether the deadline's sweep is scheduled (only while a connection is open)."""
        return self._sweep is not None

    def admit(self, connection: GuardedConnection) -> None:
        """Count ``connection`` live and make sure the sweep runs."""
        self.live.add(connection)
        if self._sweep is None:
            self._schedule(asyncio.get_running_loop())

    def _schedule(self, loop: asyncio.AbstractEventLoop) -> None:
        every = min(1.0, max(0.01, self.header_timeout_s / 4))
        self._sweep = loop.call_later(every, self._sweep_heads, loop)

    def _sweep_heads(self, loop: asyncio.AbstractEventLoop) -> None:
        self._sweep = None
        now = loop.time()
        for connection in [c for c in self.live if c.head_overdue(now, self.header_timeout_s)]:
            self.counters.count("head_timeouts")
            connection.close_overdue(self.header_timeout_s)
        if self.live:
            self._schedule(loop)

    def close(self) -> None:
        """Stop the sweep (the site is stopping)."""
        if self._sweep is not None:
            self._sweep.cancel()
            self._sweep = None


CONNECTIONS = web.AppKey("connections", ConnectionGuard)


class GuardedConnection(asyncio.Protocol):
    """aiohttp's protocol for one connection, behind the cap and the head deadline."""

    def __init__(self, guard: ConnectionGuard, server: Server) -> None:
        self._guard = guard
        self._server = server
        self._inner: RequestHandler | None = None
        self._transport: asyncio.Transport | None = None
        self._head_since: float | None = None
        """When the head now awaited began to be awaited; ``None`` between heads."""
        self._began = False
        """Whether the head now awaited has begun (some of its bytes arrived)."""
        self._tail = b""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        guard = self._guard
        self._transport = transport
        if len(guard.live) >= guard.max_connections:
            guard.counters.count("refused_full")
            transport.write(FULL_REPLY)
            transport.close()
            return
        guard.admit(self)
        self._inner = self._server()
        self._inner.connection_made(transport)
        self._head_since = asyncio.get_running_loop().time()  # a silent one runs out too

    def head_overdue(self, now: float, timeout_s: float) -> bool:
        """Whether the head awaited has been awaited ``timeout_s`` or more by ``now``."""
        return self._head_since is not None and now - self._head_since >= timeout_s

    def close_overdue(self, timeout_s: float) -> None:
        """Close this connection for a late head: with a 408 if it had begun one."""
        self._head_since = None
        transport = self._transport
        if transport is None or transport.is_closing():
            return
        if self._began:
            transport.write(head_timeout_reply(timeout_s))
        transport.close()

    def data_received(self, data: bytes) -> None:
        inner = self._inner
        if inner is None:
            return
        if data.endswith(b"\r\n\r\n"):  # the common case: whole heads, none begun after
            self._head_since, self._began, self._tail = None, False, b""
        else:
            self._watch_heads(data)
        inner.data_received(data)

    def _watch_heads(self, data: bytes) -> None:
        """Follow where request heads end; the deadline runs while one is incomplete."""
        seen = self._tail + data if self._tail else data
        crlf, lf = seen.rfind(b"\r\n\r\n"), seen.rfind(b"\n\n")
        end = max(crlf + 4 if crlf >= 0 else -1, lf + 2 if lf >= 0 else -1)
        if end < 0:  # no head ended here: this is (more of) the head awaited
            if self._head_since is None:
                self._head_since = asyncio.get_running_loop().time()
            self._began = True
            self._tail = seen[-3:]
            return
        if end < len(seen):  # the last head ended and the next one began
            self._head_since = asyncio.get_running_loop().time()
            self._began = True
        else:
            self._head_since, self._began = None, False
        self._tail = seen[max(end, len(seen) - 3) :]

    def eof_received(self) -> None:
        if self._inner is not None:
            self._inner.eof_received()

    def pause_writing(self) -> None:
        if self._inner is not None:
            self._inner.pause_writing()

    def resume_writing(self) -> None:
        if self._inner is not None:
            self._inner.resume_writing()

    def connection_lost(self, exc: Exception | None) -> None:
        self._head_since = None
        self._transport = None
        if self._inner is not None:
            self._guard.live.discard(self)
            self._inner.connection_lost(exc)


def connection_budget(wanted: int) -> int:
    """Connections the process can hold: ``wanted``, raising the soft fd limit if need be."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = wanted + FD_RESERVE
    if soft != resource.RLIM_INFINITY and soft < need:
        target = need if hard == resource.RLIM_INFINITY else min(need, hard)
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    if soft != resource.RLIM_INFINITY and soft < need:
        allowed = max(1, soft - FD_RESERVE)
        log.warning(
            "--max-connections %d is beyond the file-descriptor limit %d; "
            "taking at most %d connections",
            wanted,
            soft,
            allowed,
        )
        return allowed
    return wanted


class QuietAcceptErrors:
    """A loop exception handler: accept() at the fd limit is one line a minute, counted.

    asyncio reports every failed ``accept()`` through the loop's exception handler, with
    a traceback; anything else goes on to the handler that was there before.
    """

    EVERY_S = 60.0

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._previous = loop.get_exception_handler()
        self._last = -self.EVERY_S
        self.suppressed = 0

    def __call__(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        err = context.get("exception")
        if (
            isinstance(err, OSError)
            and err.errno in FD_LIMIT_ERRNOS
            and "accept" in str(context.get("message", ""))
        ):
            now = time.monotonic()
            if now - self._last < self.EVERY_S:
                self.suppressed += 1
                return
            log.warning(
                "cannot accept connections: %s (%d more since the last report; "
                "raise the fd limit or lower --max-connections)",
                err.strerror or err,
                self.suppressed,
            )
            self._last, self.suppressed = now, 0
            return
        if self._previous is not None:
            self._previous(loop, context)
        else:
            loop.default_exception_handler(context)


class ParserRejections(logging.Filter):
    """aiohttp logs every request its parser rejects at ERROR with a traceback (and answers
    it 400): make that one WARNING line, at most one every ``EVERY_S``, counted."""

    EVERY_S = 10.0

    def __init__(self) -> None:
        super().__init__()
        self._last = -self.EVERY_S
        self.suppressed = 0

    def filter(self, record: logging.LogRecord) -> bool:
        err = record.exc_info[1] if record.exc_info else None
        if record.levelno < logging.ERROR or not isinstance(err, HttpProcessingError):
            return True
        now = time.monotonic()
        if now - self._last < self.EVERY_S:
            self.suppressed += 1
            return False
        lines = str(err.message).strip().splitlines() or ["no reason given"]
        peer = record.args[0] if isinstance(record.args, tuple) and record.args else "unknown"
        record.levelno, record.levelname = logging.WARNING, "WARNING"
        record.msg = "refused a malformed request from %s: %s (%d more since the last report)"
        record.args = (peer, lines[0].rstrip(":"), self.suppressed)
        record.exc_info, record.exc_text = None, None
        self._last, self.suppressed = now, 0
        return True


def quiet_parser_rejections() -> None:
    """Install :class:`ParserRejections` on aiohttp's server logger (once)."""
    server_log = logging.getLogger("aiohttp.server")
    if not any(isinstance(f, ParserRejections) for f in server_log.filters):
        server_log.addFilter(ParserRejections())


class GuardedSite(web.BaseSite):
    """A TCP site whose connections pass the :class:`ConnectionGuard`."""

    __slots__ = ("_host", "_port", "guard")

    def __init__(
        self, runner: web.BaseRunner, settings: ServerSettings, guard: ConnectionGuard
    ) -> None:
        super().__init__(runner)
        self._host = settings.host
        self._port = settings.port
        self.guard = guard

    @property
    def name(self) -> str:
        return str(URL.build(scheme="http", host=self._host or "0.0.0.0", port=self._port))

    @property
    def dual_stack(self) -> bool:
        """True when the site takes IPv4 and IPv6 on one socket (``--host ::``)."""
        return self._host == "::" and socket.has_dualstack_ipv6()

    async def stop(self) -> None:
        self.guard.close()
        await super().stop()

    async def start(self) -> None:
        await super().start()
        loop = asyncio.get_running_loop()
        server = self._runner.server
        assert server is not None
        guard = self.guard

        def factory() -> GuardedConnection:
            return GuardedConnection(guard, server)

        if self.dual_stack:
            sock = socket.create_server(
                ("::", self._port),
                family=socket.AF_INET6,
                backlog=self._backlog,
                reuse_port=False,
                dualstack_ipv6=True,
            )
            sock.setblocking(False)
            self._server = await loop.create_server(factory, sock=sock, backlog=self._backlog)
        else:
            self._server = await loop.create_server(
                factory, self._host, self._port, backlog=self._backlog
            )


async def start_site(
    app: web.Application, settings: ServerSettings
) -> tuple[web.AppRunner, GuardedSite]:
    """Set up ``app`` and listen as ``settings`` say; the runner to clean up and the site."""
    loop = asyncio.get_running_loop()
    loop.set_exception_handler(QuietAcceptErrors(loop))
    quiet_parser_rejections()
    guard = ConnectionGuard(connection_budget(settings.max_connections), settings.header_timeout_s)
    app[CONNECTIONS] = guard
    runner = web.AppRunner(
        app,
        handle_signals=False,
        access_log=None,
        shutdown_timeout=2.0,
        keepalive_timeout=settings.keepalive_timeout_s,
    )
    await runner.setup()
    site = GuardedSite(runner, settings, guard)
    try:
        await site.start()
    except BaseException:
        await runner.cleanup()
        raise
    return runner, site
