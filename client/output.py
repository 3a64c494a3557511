"""Where augmented frames go: JPEG files with frames.jsonl, a progress bar, an MJPEG stream.

Every frame is written (and the JSON line flushed) as soon as it is ready, so an interrupted
run keeps everything written so far. The MJPEG re-server shares one encoded frame among all
viewers; a slow viewer skips frames rather than queueing them.
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import sys
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

from aiohttp import web
from tqdm import tqdm

from protocol import mjpeg

logger = logging.getLogger(__name__)

FRAME_NAME = "frame_{index:06d}.jpg"
INDEX_NAME = "frames.jsonl"


class FrameWriter:
    """Writes ``DIR/frame_000001.jpg``, ... and one line per frame in ``DIR/frames.jsonl``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        for stale in out_dir.glob("frame_*.jpg"):
            stale.unlink()
        self._index: IO[str] | None = (out_dir / INDEX_NAME).open("w", encoding="utf-8")
        self.count = 0

    def write(self, jpeg: bytes, record: dict[str, Any]) -> Path:
        """Write the next frame and its record; returns the JPEG's path."""
        if self._index is None:
            raise ValueError(f"frame writer for {self.out_dir} is closed")
        self.count += 1
        path = self.out_dir / FRAME_NAME.format(index=self.count)
        path.write_bytes(jpeg)
        line = {"index": self.count, "file": path.name, **record}
        self._index.write(json.dumps(line, allow_nan=False) + "\n")
        self._index.flush()
        return path

    def close(self) -> None:
        """Close frames.jsonl; idempotent."""
        if self._index is not None:
            self._index.close()
            self._index = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass
class RunStats:
    """What a run did, for the summary line."""

    frames: int = 0
    malformed: int = 0
    """Replies that could not be framed or lack a part their resource needs."""
    refused: int = 0
    """Well-framed replies whose status is not 200 (403, 404, a 503 retried to the end)."""
    repeats: int = 0
    """Replies carrying the camera frame already used (same TickCount and image)."""
    retries: int = 0
    """Connection errors retried."""
    busy_retries: int = 0
    """429/503 replies asked again."""
    kept_bad: int = 0
    """Bad replies saved all the same (``record`` keeps every reply's bytes)."""
    without_image: int = 0
    """Well-formed text replies (``laser.txt``) that have no image to fuse."""
    started: float = field(default_factory=time.perf_counter)
    interrupted: bool = False

    @property
    def bad(self) -> int:
        """Replies that count against ``--max-errors``: malformed ones and HTTP refusals."""
        return self.malformed + self.refused

    @property
    def elapsed_s(self) -> float:
        """Seconds since the run started."""
        return time.perf_counter() - self.started

    @property
    def fps(self) -> float:
        """Frames written per second."""
        elapsed = self.elapsed_s
        return self.frames / elapsed if elapsed > 0 else 0.0

    def summary(self, out_dir: Path, what: str = "frames") -> str:
        """One line: frames (or ``what``), where, how fast, what was skipped and retried."""
        state = " (interrupted)" if self.interrupted else ""
        text = f", {self.without_image} replies without an image" if self.without_image else ""
        if self.kept_bad:
            text += f" ({self.kept_bad} bad replies saved all the same)"
        return (
            f"wrote {self.frames} {what} to {out_dir} in {self.elapsed_s:.1f} s "
            f"({self.fps:.1f} fps); {self.malformed} malformed replies skipped, "
            f"{self.refused} HTTP refusals, {self.repeats} repeated frames skipped, "
            f"{self.retries} connection retries, {self.busy_retries} 429/503 retries"
            f"{text}{state}"
        )


class Progress:
    """A tqdm bar with frames per second, shown only when stderr is a terminal."""

    def __init__(self, total: int | None, description: str, stream: IO[str] | None = None):
        out = stream if stream is not None else sys.stderr
        self._bar = tqdm(
            total=total,
            desc=description,
            unit="frame",
            file=out,
            disable=not out.isatty(),
            dynamic_ncols=True,
            leave=False,
        )

    def update(self, stats: RunStats) -> None:
        """One more frame done."""
        self._bar.set_postfix(fps=f"{stats.fps:.1f}", skipped=stats.malformed, refresh=False)
        self._bar.update(1)

    def close(self) -> None:
        """Remove the bar."""
        self._bar.close()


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
