"""Test servers in a thread of their own, so the in-process, synchronous ``main()`` reaches them.

Load with ``importlib`` (see the test modules that use it): the tests are not a package.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Awaitable, Callable
from types import TracebackType
from typing import Any, Self


class ThreadLoop:
    """An event loop running in a daemon thread."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()

    def call(self, factory: Callable[[], Awaitable[Any]]) -> Any:
        """Run ``factory()`` on the loop and wait for its result."""

        async def run() -> Any:
            return await factory()

        return asyncio.run_coroutine_threadsafe(run(), self.loop).result(timeout=10)

    def close(self) -> None:
        """Stop the loop, join its thread, close it."""
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5)
        self.loop.close()


Handler = Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]]


class RawTcpServer:
    """A raw asyncio TCP server on 127.0.0.1; ``handler`` answers each connection.

    Context-managed: listening from ``__enter__`` (``port``, ``url``) until ``__exit__``.
    """

    def __init__(self, handler: Handler) -> None:
        self._handler = handler
        self._thread: ThreadLoop | None = None
        self._server: asyncio.Server | None = None
        self.port = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> Self:
        self._thread = ThreadLoop()

        async def start() -> asyncio.Server:
            return await asyncio.start_server(self._handler, "127.0.0.1", 0)

        self._server = self._thread.call(start)
        self.port = int(self._server.sockets[0].getsockname()[1])
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        server, thread = self._server, self._thread
        self._server = self._thread = None
        if thread is None:
            return
        if server is not None:

            async def close() -> None:
                server.close()
                await server.wait_closed()

            thread.call(close)
        thread.close()
