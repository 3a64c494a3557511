"""What lets a caching proxy in front serve each camera frame once to all its viewers.

Every read-only reply names its frame in an ``ETag`` and is stale for nginx from the start
(``X-Accel-Expires: @1``: nginx counts validity in whole seconds, a frame lasts a fraction
of one). A cache revalidating the frame it holds (``If-None-Match`` naming the latest frame)
is answered as soon as the next frame is captured, so the cache asks about once per frame
per resource and serves the frame it has to everyone meanwhile (deploy/nginx.conf).
"""

from __future__ import annotations

from aiohttp import hdrs, web

from protocol.names import ACCEL_EXPIRES
from server.robot import Robot, Snapshot, UnavailableError


def frame_etag(snapshot: Snapshot) -> str:
    """The ``ETag`` of every reply built from ``snapshot``: its TickCount.

    Snapshots of one instant share it (under ``--clock steps`` a standing robot's frames are
    one frame), so a recording of an unchanged project is the same bytes again.
    """
    return f'"{snapshot.tick_count_ms}"'


def frame_headers(snapshot: Snapshot) -> dict[str, str]:
    """The headers a caching proxy needs on a read-only reply from ``snapshot``."""
    return {"ETag": frame_etag(snapshot), ACCEL_EXPIRES: "@1"}


async def snapshot_for(request: web.Request, robot: Robot, frame_s: float) -> Snapshot:
    """The latest snapshot; the next one when ``request`` revalidates the latest.

    The wait is at most two frame periods (``frame_s`` each); after that the latest
    snapshot answers, as to anyone.
    """
    latest = robot.latest
    given = request.headers.get(hdrs.IF_NONE_MATCH)
    if latest is not None and given is not None:
        if frame_etag(latest) in (tag.strip() for tag in given.split(",")):
            try:
                return await robot.wait_snapshot(after_seq=latest.seq, timeout=2.0 * frame_s)
            except UnavailableError:
                pass
    return await robot.wait_snapshot()
