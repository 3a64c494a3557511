"""Who may move the robot and how often: allowed networks, the move token, the rate limit.

Moves come only from allowed networks (``--allow-move``), with the move token when one is
set (``--move-token``), and at most ``move_rate`` per second per client. Read-only services
answer everyone.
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


class MoveAccess:
    """Authorisation and rate limit for moves."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self._networks = settings.allowed_networks()
        self._buckets: dict[str, tuple[float, float]] = {}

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
            given = request.headers.get(TOKEN_HEADER) or request.query.get("token") or ""
            if not hmac.compare_digest(given.encode(), token.encode()):
                return web.HTTPForbidden(
                    text=f"move {move.value} needs the move token "
                    f"(header {TOKEN_HEADER} or query token=)\n"
                )
        if not self._take(str(address)):
            rate = self.settings.move_rate
            return web.HTTPTooManyRequests(
                text=f"too many moves from {address}: at most {rate:g} per second\n",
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
