"""Who may move the robot and how often: allowed networks, the move token, the rate limit.

Moves come only from allowed networks (``--allow-move``), with the move token when one is
set (``--move-token``), and at most ``move_rate`` per second per client; wrong tokens have a
bucket of their own, so guessing one meets 429. Read-only services answer everyone.
"""

from __future__ import annotations

import hmac
import ipaddress
import math
import time

from aiohttp import web

from protocol.resources import Move
from server.config import ServerSettings

TOKEN_HEADER = "X-Morduc-Token"
TOKEN_FAILURES_PER_S = 1.0
TOKEN_FAILURE_BURST = 5.0
"""Wrong move tokens a client may send: one a second, after a burst of five (then 429)."""


class MoveAccess:
    """Authorisation and rate limit for moves."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self._networks = settings.allowed_networks()
        self._moves = TokenBuckets(settings.move_rate, max(1.0, settings.move_rate))
        self._token_failures = TokenBuckets(TOKEN_FAILURES_PER_S, TOKEN_FAILURE_BURST)

    def authorise(self, request: web.Request, move: Move) -> web.HTTPException | None:
        """``None`` when ``request`` may move the robot, else the 403/429 to answer."""
        peer = request.remote or ""
        try:
            address = ipaddress.ip_address(peer.split("%", 1)[0])
        except ValueError:
            return web.HTTPForbidden(text=f"moves are not allowed from {peer or 'unknown'}\n")
        if address.version == 6 and address.ipv4_mapped is not None:
            address = address.ipv4_mapped
        if not any(address in network for network in self._networks):
            return web.HTTPForbidden(
                text=f"moves are not allowed from {address}; read-only services still answer "
                "(the server's --allow-move lists who may drive)\n"
            )
        token = self.settings.move_token
        if token is not None:
            refusal = self._check_token(request, move, str(address), token)
            if refusal is not None:
                return refusal
        rate = self.settings.move_rate
        if not self._moves.take(str(address)):
            return web.HTTPTooManyRequests(
                text=f"too many moves from {address}: at most {rate:g} per second\n",
                headers={"Retry-After": str(max(1, math.ceil(1.0 / rate)))},
            )
        return None

    def _check_token(
        self, request: web.Request, move: Move, client: str, token: str
    ) -> web.HTTPException | None:
        """403 for a wrong token; 429 once ``client`` has used up its failed attempts.

        The failure bucket is looked at before the token is, so a guesser learns nothing
        more once it is empty. Header values may carry any bytes (aiohttp keeps the ones
        that are not UTF-8 as surrogates): the comparison is of bytes.
        """
        if not self._token_failures.has(client):
            return web.HTTPTooManyRequests(
                text=f"too many wrong move tokens from {client}: at most "
                f"{TOKEN_FAILURES_PER_S:g} per second\n",
                headers={"Retry-After": str(math.ceil(1.0 / TOKEN_FAILURES_PER_S))},
            )
        given = request.headers.get(TOKEN_HEADER) or request.query.get("token") or ""
        if hmac.compare_digest(_wire_bytes(given), _wire_bytes(token)):
            return None
        self._token_failures.take(client)
        return web.HTTPForbidden(
            text=f"move {move.value} needs the move token "
            f"(header {TOKEN_HEADER} or query token=)\n"
        )


def _wire_bytes(text: str) -> bytes:
    """``text`` back as the bytes it came from (undecodable bytes kept as surrogates)."""
    return text.encode("utf-8", "surrogateescape")


class TokenBuckets:
    """One token bucket per client: ``rate`` a second, bursts of up to ``capacity``."""

    def __init__(self, rate: float, capacity: float) -> None:
        self.rate = rate
        self.capacity = capacity
        self._buckets: dict[str, tuple[float, float]] = {}

    def _tokens(self, client: str, now: float) -> float:
        tokens, last = self._buckets.get(client, (self.capacity, now))
        return min(self.capacity, tokens + (now - last) * self.rate)

    def has(self, client: str) -> bool:
        """True when ``client`` has a whole token left (nothing is taken)."""
        return self._tokens(client, time.monotonic()) >= 1.0

    def take(self, client: str) -> bool:
        """Take one token from ``client``'s bucket; False when there was none."""
        now = time.monotonic()
        tokens = self._tokens(client, now)
        if tokens < 1.0:
            self._buckets[client] = (tokens, now)
            return False
        self._buckets[client] = (tokens - 1.0, now)
        if len(self._buckets) > 10_000:  # forget idle clients
            self._buckets = {
                k: v for k, v in self._buckets.items() if now - v[1] < 60.0
            }
        return True
