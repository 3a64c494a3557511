"""Who may move the robot and how often: allowed networks, the move token, the rate limit.

Moves come only from allowed networks (``--allow-move``), with the move token when one is
set (``--move-token``), and at most ``move_rate`` per second per client. Wrong tokens are
charged to a guessing bucket of the client's own; the right token never is, and always
passes. While a client's guessing bucket is empty its tokens are compared only as it
refills (one a second), so guessing gains nothing by sending faster, and the right token
waits at most that long. Read-only services answer everyone. The client is the peer, or
behind a ``--trusted-proxy`` the address that proxy names (``server.forwarded``).
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import math
import socket
import time

from aiohttp import web

from protocol.names import TOKEN_HEADER
from protocol.resources import Move
from server.config import ServerSettings
from server.forwarded import UNIX_PEER, Client, resolve_client

log = logging.getLogger(__name__)

TOKEN_FAILURES_PER_S = 1.0
TOKEN_FAILURE_BURST = 5.0
"""Wrong move tokens a client's guesses may cost: five, then one a second."""
TOKEN_WAITERS = 8
"""Moves of one client that may wait at once for its guessing bucket to refill; one more is
answered 429 at once, its token not looked at."""


class MoveAccess:
    """Authorisation and rate limit for moves."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self._networks = settings.allowed_networks()
        self._proxies = settings.trusted_proxies()
        self._trust_unix = settings.trusts_unix_proxy()
        self._moves = TokenBuckets(settings.move_rate, max(1.0, settings.move_rate))
        self._token_failures = TokenBuckets(TOKEN_FAILURES_PER_S, TOKEN_FAILURE_BURST)

    def client(self, request: web.Request) -> Client:
        """Who ``request`` comes from: its peer, or the client a trusted proxy names."""
        headers = request.headers
        return resolve_client(
            UNIX_PEER if over_unix_socket(request) else request.remote,
            headers.getall("X-Forwarded-For", []),
            headers.getall("Forwarded", []),
            self._proxies,
            self._trust_unix,
        )

    async def authorise(self, request: web.Request, move: Move) -> web.HTTPException | None:
        """``None`` when ``request`` may move the robot, else the 403/429 to answer."""
        client = self.client(request)
        address = client.address
        if address is None:
            log.info("move %s refused: %s", move.value, client.problem or client)
            return web.HTTPForbidden(
                text=f"moves are not allowed from {client}: {client.problem or 'no address'}\n"
            )
        if not any(address in network for network in self._networks):
            log.info("move %s refused: %s is outside --allow-move", move.value, client)
            return web.HTTPForbidden(
                text=f"moves are not allowed from {client}; read-only services still answer "
                "(the server's --allow-move lists who may drive)\n"
            )
        token = self.settings.move_token
        if token is not None:
            refusal = await self._check_token(request, move, client, token)
            if refusal is not None:
                log.info("move %s refused: no valid move token from %s", move.value, client)
                return refusal
        rate = self.settings.move_rate
        if not self._moves.take(str(address)):
            log.info("move %s refused: %s is above %g moves a second", move.value, client, rate)
            return web.HTTPTooManyRequests(
                text=f"too many moves from {client}: at most {rate:g} per second\n",
                headers={"Retry-After": str(max(1, math.ceil(1.0 / rate)))},
            )
        return None

    async def _check_token(
        self, request: web.Request, move: Move, client: Client, token: str
    ) -> web.HTTPException | None:
        """``None`` for the right token; 403 for a wrong one, which costs ``client`` one of
        its guesses; 429 when :data:`TOKEN_WAITERS` of its moves already wait for one.

        While the client's guessing bucket is empty the token waits for it to refill before
        it is compared, so a guesser has at most one answer a second however fast it asks.
        Header values may carry any bytes (aiohttp keeps the ones that are not UTF-8 as
        surrogates): the comparison is of bytes.
        """
        key = str(client.address)
        if not await self._token_failures.wait(key, TOKEN_WAITERS):
            return web.HTTPTooManyRequests(
                text=f"too many wrong move tokens from {client}: they are looked at "
                f"{TOKEN_FAILURES_PER_S:g} a second, and {TOKEN_WAITERS} already wait\n",
                headers={"Retry-After": str(math.ceil(1.0 / TOKEN_FAILURES_PER_S))},
            )
        given = request.headers.get(TOKEN_HEADER) or request.query.get("token") or ""
        if hmac.compare_digest(_wire_bytes(given), _wire_bytes(token)):
            return None
        self._token_failures.take(key)  # no await since wait(): the token is still there
        return web.HTTPForbidden(
            text=f"move {move.value} needs the move token "
            f"(header {TOKEN_HEADER} or query token=); none that fits came from {client}\n"
        )


def over_unix_socket(request: web.Request) -> bool:
    """Whether ``request`` came over a Unix socket (``--unix``), which has no peer address."""
    transport = request.transport
    sock = transport.get_extra_info("socket") if transport is not None else None
    return sock is not None and sock.family == socket.AF_UNIX


def _wire_bytes(text: str) -> bytes:
    """``text`` back as the bytes it came from (undecodable bytes kept as surrogates)."""
    return text.encode("utf-8", "surrogateescape")


class TokenBuckets:
    """One token bucket per client: ``rate`` a second, bursts of up to ``capacity``."""

    def __init__(self, rate: float, capacity: float) -> None:
        self.rate = rate
        self.capacity = capacity
        self._buckets: dict[str, tuple[float, float]] = {}
        self._waiting: dict[str, int] = {}

    def _tokens(self, client: str, now: float) -> float:
        tokens, last = self._buckets.get(client, (self.capacity, now))
        return min(self.capacity, tokens + (now - last) * self.rate)

    def has(self, client: str) -> bool:
        """True when ``client`` has a whole token left (nothing is taken)."""
        return self._tokens(client, time.monotonic()) >= 1.0

    async def wait(self, client: str, most: int) -> bool:
        """Wait until ``client`` has a whole token (nothing is taken); False at once, without
        waiting, when ``most`` of its callers already wait. Callers wake one by one as the
        bucket refills: one that takes the token leaves the next one waiting again."""
        if self.has(client):
            return True
        waiting = self._waiting.get(client, 0)
        if waiting >= most:
            return False
        self._waiting[client] = waiting + 1
        try:
            while not self.has(client):
                short = 1.0 - self._tokens(client, time.monotonic())
                await asyncio.sleep(max(short / self.rate, 0.001))
        finally:
            left = self._waiting[client] - 1
            if left:
                self._waiting[client] = left
            else:
                del self._waiting[client]
        return True

    def take(self, client: str) -> bool:
        """Take one token from ``client``'s bucket; False when there was none."""
        now = time.monotonic()
        tokens = self._tokens(client, now)
        if tokens < 1.0:
            self._buckets[client] = (tokens, now)
            return False
        self._buckets[client] = (tokens - 1.0, now)
        if len(self._buckets) > 10_000:  # forget idle clients
            self._buckets = {k: v for k, v in self._buckets.items() if now - v[1] < 60.0}
        return True
