"""Who may move the robot and how often: allowed networks, the move token, the rate limit.

Moves come only from allowed networks (``--allow-move``), with the move token when one is
set (``--move-token``), and at most ``move_rate`` per second per client. Read-only services
answer everyone. The client is the peer, or behind a ``--trusted-proxy`` the address that
proxy names (``server.forwarded``).
"""

from __future__ import annotations

import hmac
import logging
import math
import time

from aiohttp import web

from protocol.resources import Move
from server.config import ServerSettings
from server.forwarded import Client, resolve_client

log = logging.getLogger(__name__)

TOKEN_HEADER = "X-Morduc-Token"


class MoveAccess:
    """Authorisation and rate limit for moves."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self._networks = settings.allowed_networks()
        self._proxies = settings.trusted_proxies()
        self._buckets: dict[str, tuple[float, float]] = {}

    def client(self, request: web.Request) -> Client:
        """Who ``request`` comes from: its peer, or the client a trusted proxy names."""
        headers = request.headers
        return resolve_client(
            request.remote,
            headers.getall("X-Forwarded-For", []),
            headers.getall("Forwarded", []),
            self._proxies,
        )

    def authorise(self, request: web.Request, move: Move) -> web.HTTPException | None:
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
            given = request.headers.get(TOKEN_HEADER) or request.query.get("token") or ""
            if not hmac.compare_digest(given.encode(), token.encode()):
                log.info("move %s refused: no valid move token from %s", move.value, client)
                return web.HTTPForbidden(
                    text=f"move {move.value} needs the move token "
                    f"(header {TOKEN_HEADER} or query token=); none that fits came from {client}\n"
                )
        if not self._take(str(address)):
            rate = self.settings.move_rate
            log.info("move %s refused: %s is above %g moves a second", move.value, client, rate)
            return web.HTTPTooManyRequests(
                text=f"too many moves from {client}: at most {rate:g} per second\n",
                headers={"Retry-After": str(max(1, math.ceil(1.0 / rate)))},
            )
        return None

    def _take(self, client: str) -> bool:
        """Token bucket of ``move_rate`` moves a second, bursts of up to one second's worth."""
        rate = self.settings.move_rate
        capacity = max(1.0, rate)
        now = time.monotonic()
        tokens, last = self._buckets.get(client, (capacity, now))
        tokens = min(capacity, tokens + (now - last) * rate)
        if tokens < 1.0:
            self._buckets[client] = (tokens, now)
            return False
        self._buckets[client] = (tokens - 1.0, now)
        if len(self._buckets) > 10_000:  # forget idle clients
            self._buckets = {
                k: v for k, v in self._buckets.items() if now - v[1] < 60.0
            }
        return True
