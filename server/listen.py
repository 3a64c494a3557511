"""How the server takes connections: caps per client and in all, and a request-head deadline.

aiohttp closes idle keep-alive connections (``keepalive_timeout``) but gives a connection
that never finishes its request head all the time it wants, and takes every connection
the kernel hands it. :class:`GuardedConnection` sits between the transport and aiohttp's
protocol: a connection beyond ``--max-connections-per-client`` from its client, or beyond
``--max-connections`` in all, is answered 503 and closed at once; one that has not sent a
whole request head ``--header-timeout-s`` after its first byte (or after it opened, when it
sends nothing) is closed, with a 408 if it had begun one (the connections are looked at
every quarter of the deadline, at most a second apart). A client is a peer address, an IPv6
one's /64 (what one host is given); a trusted proxy and the ``--unix`` socket carry many
clients and count only in all. Where the server listens is :mod:`server.sites`.
"""

from __future__ import annotations

import asyncio
import ipaddress
from collections.abc import Sequence

from aiohttp import web
from aiohttp.web_protocol import RequestHandler
from aiohttp.web_server import Server

from server.config import Network
from server.counters import Counters
from server.forwarded import parse_address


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


def head_timeout_reply(seconds: float) -> bytes:
    """The 408 a connection gets that began a request head and did not finish it in time."""
    return plain_reply("408 Request Timeout", f"no whole request head within {seconds:g} s\n")


IPV6_CLIENT_PREFIX = 64
"""An IPv6 client is its /64: one host is commonly given a whole /64 to pick addresses in."""


def client_key(peername: object, shared: Sequence[Network] = ()) -> str | None:
    """What a connection from ``peername`` counts under per client: its address (an IPv6
    one's /64); ``None`` for a peer that carries many clients (one of the ``shared``
    networks, a trusted proxy's) or has no address (a Unix socket's)."""
    if not isinstance(peername, tuple) or not peername or not isinstance(peername[0], str):
        return None
    address = parse_address(peername[0])
    if address is None or any(address in network for network in shared):
        return None
    if address.version == 6:
        return str(ipaddress.IPv6Network((address, IPV6_CLIENT_PREFIX), strict=False))
    return str(address)


class ConnectionGuard:
    """The live connections of one server, its caps and its request-head deadline.

    The deadline is kept by one sweep over the live connections every quarter of it (while
    any is open), not by a timer per request: a keep-alive request costs a clock read.
    """

    def __init__(
        self,
        max_connections: int,
        header_timeout_s: float,
        max_per_client: int | None = None,
        shared: Sequence[Network] = (),
    ) -> None:
        self.max_connections = max_connections
        self.max_per_client = max_per_client if max_per_client is not None else max_connections
        self.header_timeout_s = header_timeout_s
        self.shared = tuple(shared)
        """Peers whose connections count only in all (the trusted proxies)."""
        self.live: set[GuardedConnection] = set()
        self.per_client: dict[str, int] = {}
        """Open connections by :func:`client_key` (keys with none are dropped)."""
        self.counters = Counters("refused_client", "refused_full", "head_timeouts")
        self._client_full = plain_reply(
            "503 Service Unavailable",
            f"too many connections from your address: at most {self.max_per_client} "
            "from one client\n",
            "Retry-After: 1",
        )
        self._sweep: asyncio.TimerHandle | None = None

    def stats(self) -> dict[str, int]:
        """What ``/status.json`` shows of the connections: how many are open, from how many
        clients, the most from one, the caps and the refusals."""
        return {
            "open": len(self.live),
            "max": self.max_connections,
            "clients": len(self.per_client),
            "most_from_one_client": max(self.per_client.values(), default=0),
            "max_per_client": self.max_per_client,
            **self.counters.values(),
        }

    @property
    def sweeping(self) -> bool:
        """Whether the deadline's sweep is scheduled (only while a connection is open)."""
        return self._sweep is not None

    def admit(self, connection: GuardedConnection, key: str | None) -> bytes | None:
        """Count ``connection`` (from client ``key``) live and make sure the sweep runs; or,
        when its client or the server is full, count the refusal and return its 503."""
        if key is not None and self.per_client.get(key, 0) >= self.max_per_client:
            self.counters.count("refused_client")
            return self._client_full
        if len(self.live) >= self.max_connections:
            self.counters.count("refused_full")
            return FULL_REPLY
        self.live.add(connection)
        if key is not None:
            self.per_client[key] = self.per_client.get(key, 0) + 1
        if self._sweep is None:
            self._schedule(asyncio.get_running_loop())
        return None

    def release(self, connection: GuardedConnection, key: str | None) -> None:
        """``connection`` (from client ``key``) has closed."""
        self.live.discard(connection)
        if key is not None:
            left = self.per_client.get(key, 0) - 1
            if left > 0:
                self.per_client[key] = left
            else:
                self.per_client.pop(key, None)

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
        self._client: str | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        guard = self._guard
        self._transport = transport
        self._client = client_key(transport.get_extra_info("peername"), guard.shared)
        refusal = guard.admit(self, self._client)
        if refusal is not None:
            transport.write(refusal)
            transport.close()
            return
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
            self._guard.release(self, self._client)
            self._inner.connection_lost(exc)
