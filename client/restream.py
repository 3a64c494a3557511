"""The augmented stream re-served live for a browser (``run --mjpeg-port``).

One encoded frame is shared among all viewers; a slow viewer skips frames rather than
queueing them.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from functools import partial

from aiohttp import web

from protocol import mjpeg

logger = logging.getLogger(__name__)


class MjpegServer:
    """Re-serves the augmented stream for a browser: ``/`` a page, ``/stream.mjpg`` the stream.

    ``/frame.jpg`` is the latest frame. Every viewer gets the newest frame when it is ready
    for one, never a backlog.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8090) -> None:
        self.host = host
        self.port = port
        self._latest: bytes | None = None
        self._sequence = 0
        self._changed: asyncio.Condition | None = None
        self._runner: web.AppRunner | None = None
        self._closing = False

    @property
    def url(self) -> str:
        """Where a browser finds the stream."""
        return f"http://{self.host}:{self.port}/"

    async def start(self) -> None:
        """Listen; raises ``OSError`` if the port is taken."""
        self._changed = asyncio.Condition()
        app = web.Application()
        app.router.add_get("/", self._page)
        app.router.add_get("/stream.mjpg", self._stream)
        app.router.add_get("/frame.jpg", self._frame)
        self._runner = web.AppRunner(app, handle_signals=False, shutdown_timeout=1.0)
        await self._runner.setup()
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((self.host, self.port))
        except OSError as err:
            listener.close()
            await self._runner.cleanup()
            self._runner = None
            raise OSError(
                err.errno,
                f"MJPEG stream: cannot listen on {self.host}:{self.port}: {err.strerror}",
            ) from err
        self.port = int(listener.getsockname()[1])
        await web.SockSite(self._runner, listener).start()
        logger.info("MJPEG stream on %s", self.url)

    async def publish(self, jpeg: bytes) -> None:
        """Make ``jpeg`` the latest frame and wake the viewers."""
        self._latest = jpeg
        self._sequence += 1
        if self._changed is not None:
            async with self._changed:
                self._changed.notify_all()

    async def stop(self) -> None:
        """Close the viewers' streams and stop listening; idempotent."""
        self._closing = True
        if self._changed is not None:
            async with self._changed:
                self._changed.notify_all()
        if self._runner is not None:
            runner, self._runner = self._runner, None
            await runner.cleanup()

    def _has_news(self, seen: int) -> bool:
        return self._sequence != seen or self._closing

    async def _page(self, request: web.Request) -> web.Response:
        return web.Response(
            text="<!doctype html><title>Morduc teleguide</title>"
            '<body style="margin:0;background:#000">'
            '<img src="/stream.mjpg" style="max-width:100%" alt="augmented stream"></body>',
            content_type="text/html",
        )

    async def _frame(self, request: web.Request) -> web.Response:
        if self._latest is None:
            return web.Response(status=503, text="no frame yet\n")
        return web.Response(body=self._latest, content_type="image/jpeg")

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(
            headers={
                "Content-Type": mjpeg.CONTENT_TYPE,
                "Cache-Control": "no-cache",
            }
        )
        await response.prepare(request)
        await response.write(mjpeg.stream_start())
        seen = 0
        changed = self._changed
        assert changed is not None
        while not self._closing:
            async with changed:
                await changed.wait_for(partial(self._has_news, seen))
            if self._closing or self._latest is None:
                break
            seen, jpeg = self._sequence, self._latest
            try:
                await response.write(mjpeg.stream_part(jpeg))
            except (ConnectionError, RuntimeError):
                break
        return response
