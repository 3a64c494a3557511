"""Where the server listens, behind the :class:`~server.listen.ConnectionGuard`: TCP
(dual-stack for ``--host ::``) and the ``--unix`` socket; quiet at the fd limit and about
requests aiohttp's parser refuses (one line a while, counted, never a traceback).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import resource
import socket
import stat
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import web
from aiohttp.http_exceptions import HttpProcessingError
from yarl import URL

from server.config import ServerSettings, SettingsError
from server.listen import CONNECTIONS, ConnectionGuard, GuardedConnection

log = logging.getLogger(__name__)

FD_RESERVE = 64
"""File descriptors kept for everything but connections (sources, pools, log files)."""
FD_LIMIT_ERRNOS = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})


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
        factory = _factory(self._runner, self.guard)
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


def _factory(runner: web.BaseRunner, guard: ConnectionGuard) -> Callable[[], GuardedConnection]:
    server = runner.server
    assert server is not None

    def factory() -> GuardedConnection:
        return GuardedConnection(guard, server)

    return factory


class GuardedUnixSite(web.BaseSite):
    """The ``--unix`` socket, its connections through the same :class:`ConnectionGuard`.

    The socket file gets ``--unix-mode`` before the socket listens, so no one else can
    connect in between; a stale socket file is replaced, anything else at the path (a
    file, a server listening there) is an error; the file goes when the site stops.
    """

    __slots__ = ("_inode", "_mode", "_path", "guard")

    def __init__(
        self, runner: web.BaseRunner, path: Path, mode: int, guard: ConnectionGuard
    ) -> None:
        super().__init__(runner)
        self._path = path
        self._mode = mode
        self._inode: int | None = None
        self.guard = guard

    @property
    def name(self) -> str:
        return f"http://unix:{self._path}:"

    async def start(self) -> None:
        """Listen; :class:`SettingsError` naming the path where that cannot be done."""
        await super().start()
        path = self._path
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            _clear_stale_socket(path)
            sock.bind(str(path))
            os.chmod(path, self._mode)  # before listen(): until then connect() is refused
            self._inode = os.stat(path).st_ino
            sock.listen(self._backlog)
            sock.setblocking(False)
        except OSError as err:
            sock.close()
            raise SettingsError(f"cannot listen on --unix {path}: {err.strerror or err}") from err
        loop = asyncio.get_running_loop()
        self._server = await loop.create_unix_server(
            _factory(self._runner, self.guard), sock=sock, backlog=self._backlog
        )

    async def stop(self) -> None:
        await super().stop()
        with contextlib.suppress(OSError):
            if os.stat(self._path).st_ino == self._inode:  # ours, not a later server's
                self._path.unlink()


def _clear_stale_socket(path: Path) -> None:
    """Remove a socket file at ``path`` that no server listens on; ``OSError`` saying what
    is there instead (a file, a server listening)."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(mode):
        raise OSError(errno.EEXIST, "it exists and is not a socket")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect(str(path))
    except (ConnectionRefusedError, FileNotFoundError):
        path.unlink(missing_ok=True)  # left by a server that ended without removing it
        return
    finally:
        probe.close()
    raise OSError(errno.EADDRINUSE, "another server listens on it")


async def start_site(
    app: web.Application, settings: ServerSettings
) -> tuple[web.AppRunner, GuardedSite]:
    """Set up ``app`` and listen as ``settings`` say (TCP, and ``--unix`` where given); the
    runner to clean up and the TCP site."""
    loop = asyncio.get_running_loop()
    loop.set_exception_handler(QuietAcceptErrors(loop))
    quiet_parser_rejections()
    guard = ConnectionGuard(
        connection_budget(settings.max_connections),
        settings.header_timeout_s,
        settings.max_connections_per_client,
        settings.trusted_proxies(),
    )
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
        if settings.unix is not None:
            unix = GuardedUnixSite(runner, settings.unix, settings.unix_permissions(), guard)
            await unix.start()
    except BaseException:
        await runner.cleanup()
        raise
    return runner, site
