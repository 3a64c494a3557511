"""Who may move the robot, how often, and whether a step is safe to make.

A forward step is refused when the laser's nearest return in the robot's path (its width
plus a margin, ahead) is nearer than ``safety_stop_mm``, when a front bumper is pressed, or
when the laser is stale or missing. Backward steps and turns are always allowed: they are
how the driver gets out. Moves come only from allowed networks, with the move token when
one is set, and at most ``move_rate`` per second per client.
"""

from __future__ import annotations

import hmac
import ipaddress
import math
import time
from dataclasses import dataclass

import numpy as np
from aiohttp import web

from protocol.headers import LASER_SAMPLES
from protocol.resources import Move
from server.config import ServerSettings
from server.robot import Snapshot

TOKEN_HEADER = "X-Morduc-Token"
FRONT_BUMPERS = (14, 15, 0, 1, 2)
"""Bumpers within 45 degrees of straight ahead (bit 0 ahead, counter-clockwise)."""
_COS = np.cos(np.radians(np.arange(LASER_SAMPLES)))
_SIN = np.sin(np.radians(np.arange(LASER_SAMPLES)))


@dataclass(frozen=True, slots=True)
class MotionVerdict:
    """Whether a move was made, and why not; the ``X-Morduc-Motion`` header's value."""

    allowed: bool
    reason: str = ""
    distance_mm: float | None = None

    def header(self) -> str:
        """``ok``, ``refused obstacle 240``, ``refused bumper``, ``refused laser stale``."""
        if self.allowed:
            return "ok"
        if self.distance_mm is not None:
            return f"refused {self.reason} {round(self.distance_mm)}"
        return f"refused {self.reason}"


def nearest_in_path(
    ranges_mm: np.ndarray, half_width_mm: float
) -> float | None:
    """Nearest distance ahead of the returns inside a corridor ``half_width_mm`` each side.

    Parameters
    ----------
    ranges_mm : (181,) float array, NaN where there is no return; index = bearing degrees.
    """
    x = ranges_mm * _COS
    y = ranges_mm * _SIN
    inside = (np.abs(x) <= half_width_mm) & (y > 0)
    if not np.any(inside):
        return None
    return float(np.nanmin(y[inside]))


class MotionGate:
    """Authorisation, rate limit and safety for moves."""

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

    def safe(self, move: Move, snapshot: Snapshot) -> MotionVerdict:
        """Whether ``move`` may be made from the state in ``snapshot``."""
        if move is not Move.FORWARD:
            return MotionVerdict(True)
        if any(snapshot.drive.collisions >> bit & 1 for bit in FRONT_BUMPERS):
            return MotionVerdict(False, "bumper")
        if snapshot.laser is None:
            return MotionVerdict(False, "laser missing")
        if snapshot.laser_stale:
            return MotionVerdict(False, "laser stale")
        half = self.settings.robot_width_mm / 2.0 + self.settings.path_margin_mm
        nearest = nearest_in_path(snapshot.laser.ranges_mm(), half)
        if nearest is not None and nearest < self.settings.safety_stop_mm:
            return MotionVerdict(False, "obstacle", nearest)
        return MotionVerdict(True)
