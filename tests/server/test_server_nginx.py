"""The robot behind a real nginx running ``deploy/nginx.conf``: headers, access, cache, streams.

nginx listens on a free loopback port and reaches the simulated robot over its ``--unix``
socket, the only proxy the robot trusts. The clients speak from three loopback addresses:
127.0.0.1 and 127.0.0.3 (inside ``--allow-move``, as 10.0.0.0/24 is) and 127.0.0.2
(outside). Skips where nginx is not installed.
"""

from __future__ import annotations

import asyncio
import http.client
import json
import resource
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from protocol.headers import parse_data_header, parse_server_header
from server.process import SimulatedServer
from tests.conftest import REQUIRE_PEERS, load_module

REPO = Path(__file__).resolve().parents[2]


nginx: Any = load_module(REPO / "tests" / "nginx_proxy.py")
load: Any = load_module(REPO / "bench" / "_load.py")  # _wrk imports it by that name
wrk: Any = load_module(REPO / "bench" / "_wrk.py")

pytestmark = [
    pytest.mark.slow,  # each test drives a real nginx in front of a server process
    pytest.mark.skipif(
        nginx.nginx_binary() is None, reason="nginx not found: apt-get install nginx-light"
    ),
]

INSIDE, OUTSIDE, OTHER = "127.0.0.1", "127.0.0.2", "127.0.0.3"
REMOTE = "10.0.0.0/24"
"""Allowed clients that only a proxy could name (none of them connects here)."""
TOKEN = "s3cret-token"
MOVE = {"X-Morduc-Token": TOKEN}
READ_ONLY = ["/datilaserandImg.jpg", "/stereo.jpg", "/laser.txt", "/scan.json?source=laser"]


@pytest.fixture(scope="module")
def robot() -> Iterator[SimulatedServer]:
    args = [
        "--allow-move",
        f"{INSIDE}/32,{OTHER}/32,{REMOTE}",
        "--move-rate",
        "2",
        "--move-token",
        TOKEN,
        "--width",
        "160",
        "--height",
        "120",
        *nginx.ROBOT_ARGS,
    ]
    folder = nginx.socket_folder()
    try:
        with SimulatedServer(scene="empty", extra_args=args, unix=folder / "robot.sock") as s:
            yield s
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def proxy(robot: SimulatedServer) -> Iterator[Any]:
    assert robot.unix is not None
    with nginx.in_front_of(robot.unix) as running:
        yield running


class Reply:
    def __init__(self, response: http.client.HTTPResponse) -> None:
        self.status = response.status
        self.headers = response.headers
        self.body = response.read()


def get(port: int, path: str, source: str = INSIDE, **headers: str) -> Reply:
    connection = http.client.HTTPConnection(
        "127.0.0.1", port, timeout=10, source_address=(source, 0)
    )
    try:
        connection.request("GET", path, headers=headers)
        return Reply(connection.getresponse())
    finally:
        connection.close()


def status(robot: SimulatedServer) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(get(robot.port, "/status.json").body)
    return data


def test_odometry_and_laser_pass_intact_and_bodies_match(
    robot: SimulatedServer, proxy: Any
) -> None:
    for path in ("/datilaserandImg.jpg", "/laser.txt"):
        for _ in range(100):  # until both replies come from the same frame
            via = get(proxy.port, path)
            direct = get(robot.port, path)
            if via.headers["ETag"] == direct.headers["ETag"]:
                break
        assert via.headers["ETag"] == direct.headers["ETag"], "no common frame in 100 tries"
        assert via.status == direct.status == 200
        for name in ("Server", "Data", "Content-Type", "X-Morduc-Resource", "X-Laser-Age-Ms"):
            assert via.headers[name] == direct.headers[name], name
        assert via.body == direct.body
        assert int(via.headers["Content-Length"]) == len(via.body)
        parse_data_header(via.headers["Data"])
        assert "X-Accel-Expires" not in via.headers  # nginx keeps its own header to itself
        assert via.headers["X-Cache-Status"] in ("MISS", "EXPIRED", "STALE", "UPDATING", "HIT")
    image = get(proxy.port, "/datilaserandImg.jpg")
    odometry = parse_server_header(image.headers["Server"])
    assert odometry.tick_count_ms > 0
    assert cv2.imdecode(np.frombuffer(image.body, np.uint8), cv2.IMREAD_COLOR) is not None


def test_moves_through_the_proxy_by_the_real_client(robot: SimulatedServer, proxy: Any) -> None:
    refused = get(proxy.port, "/laser.lft.txt", source=OUTSIDE, **MOVE)
    assert refused.status == 403
    assert (
        b"moves are not allowed from 127.0.0.2 (via the proxy on the unix socket)" in refused.body
    )
    # what the outside client claims about itself goes nowhere: nginx appends its peer,
    # and drops Forwarded
    claimed = get(
        proxy.port,
        "/laser.lft.txt",
        source=OUTSIDE,
        **{"X-Forwarded-For": INSIDE, "Forwarded": f"for={INSIDE}"},
        **MOVE,
    )
    assert claimed.status == 403
    first = get(proxy.port, "/stereo.lft.jpg", **MOVE)
    second = get(proxy.port, "/stereo.lft.jpg", **MOVE)
    assert first.status == second.status == 200
    assert first.headers["X-Morduc-Motion"] == second.headers["X-Morduc-Motion"] == "ok"
    turned = [parse_server_header(r.headers["Server"]).theta_deg for r in (first, second)]
    assert turned[0] != turned[1]  # each move reached the robot: none came from the cache
    assert "X-Cache-Status" not in first.headers


def test_spoofed_forwarded_for_straight_to_the_server_changes_nothing(
    robot: SimulatedServer,
) -> None:
    for headers in ({"X-Forwarded-For": INSIDE}, {"Forwarded": f"for={INSIDE}"}):
        refused = get(robot.port, "/laser.lft.txt", source=OUTSIDE, **headers, **MOVE)
        assert refused.status == 403
        assert b"moves are not allowed from 127.0.0.2;" in refused.body


def test_a_viewer_on_the_robots_machine_cannot_pose_as_the_proxy(
    robot: SimulatedServer,
) -> None:
    # 127.0.0.1 is where a TCP proxy on this machine would come from: straight to the
    # robot from there, naming a new allowed client in each request to dodge the rate limit
    started = time.monotonic()
    answers = [
        get(
            robot.port,
            "/laser.rgh.txt",
            source=INSIDE,
            **{"X-Forwarded-For": f"10.0.0.{n}"},
            **MOVE,
        )
        for n in range(40)
    ]
    elapsed = time.monotonic() - started
    moved = [a for a in answers if a.status == 200]
    # it is only ever itself: one bucket, --move-rate 2 after a burst of 2 (an upper bound)
    assert len(moved) <= 2 + 2 * elapsed + 1, [a.status for a in answers]
    limited = [a for a in answers if a.status == 429]
    assert limited and all(a.body.startswith(b"too many moves from 127.0.0.1:") for a in limited)
    posing = get(robot.port, "/laser.rgh.txt", source=OUTSIDE, **{"X-Forwarded-For": OTHER}, **MOVE)
    assert posing.status == 403 and b"moves are not allowed from 127.0.0.2;" in posing.body


def test_a_move_token_in_the_url_never_reaches_nginxs_error_log(tmp_path: Path) -> None:
    # the robot is down: nginx logs every request it cannot pass on, with its request line
    with nginx.in_front_of(tmp_path / "nobody-listens.sock") as down:
        in_url = [
            "/laser.fow.txt?token=url-secret-1",
            "/laser.fow.txt?view=x&TOKEN=url-secret-2",
            "/laser.fow.txt?%74ok%65n=url-secret-3",
        ]
        for path in in_url:
            refused = get(down.port, path)
            assert refused.status == 400, path
            assert b"X-Morduc-Token header, not in the URL" in refused.body
        assert get(down.port, "/laser.fow.txt", **{"X-Morduc-Token": "header-secret"}).status == 502
        assert get(down.port, "/laser.txt?tokens=1").status == 502  # another name passes
        log = down.error_log()
    # the 502s were logged with their request lines, queries and all; the secrets were not
    assert "connect() to unix:" in log and "/laser.txt?tokens=1" in log
    for secret in ("url-secret", "header-secret"):
        assert secret not in log


def test_the_rate_limit_counts_each_real_client_apart(robot: SimulatedServer, proxy: Any) -> None:
    statuses = [get(proxy.port, "/laser.rgh.txt", **MOVE).status for _ in range(6)]
    assert 429 in statuses, statuses  # --move-rate 2: a burst of 6 meets the limit
    limited = get(proxy.port, "/laser.rgh.txt", **MOVE)
    assert limited.status == 429 and b"too many moves from 127.0.0.1" in limited.body
    other = get(proxy.port, "/laser.rgh.txt", source=OTHER, **MOVE)
    assert other.status == 200, other.body  # 127.0.0.3 has a bucket of its own


def test_status_is_never_cached(robot: SimulatedServer, proxy: Any) -> None:
    counts = [
        json.loads(get(proxy.port, "/status.json").body)["http"]["requests"] for _ in range(3)
    ]
    assert counts[0] < counts[1] < counts[2]


def stream_parts(response: http.client.HTTPResponse) -> Iterator[bytes]:
    """Each JPEG of a multipart stream as soon as it has arrived whole (chunked or not)."""
    buffer = b""
    while True:
        marker = buffer.find(b"Content-Length: ")
        if marker >= 0 and b"\r\n\r\n" in buffer[marker:]:
            length_text, rest = buffer[marker + 16 :].split(b"\r\n\r\n", 1)
            length = int(length_text.split(b"\r\n", 1)[0])
            if len(rest) >= length:
                yield rest[:length]
                buffer = rest[length:]
                continue
        chunk = response.read1(65536)
        assert chunk, "the stream ended"
        buffer += chunk


def test_stream_flows_through_the_proxy_frame_by_frame(proxy: Any) -> None:
    connection = http.client.HTTPConnection("127.0.0.1", proxy.port, timeout=10)
    try:
        connection.request("GET", "/stream.mjpg?view=laser")
        response = connection.getresponse()
        assert response.status == 200
        assert response.headers["Content-Type"].startswith("multipart/x-mixed-replace")
        parts = stream_parts(response)
        # a stream never ends: every frame that arrives was passed on while it flows
        jpegs = [next(parts) for _ in range(8)]
    finally:
        connection.close()
    for jpeg in jpegs:
        assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR) is not None


def test_a_thousand_viewers_cost_the_robot_one_request_per_resource_per_frame(
    robot: SimulatedServer, proxy: Any
) -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < 4096 <= hard or soft < hard < 4096:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    before = status(robot)
    if wrk.WRK is None and REQUIRE_PEERS:
        pytest.fail("wrk not found: apt-get install wrk (MORDUC_REQUIRE_PEERS=1 asks for it)")
    if wrk.WRK is not None:
        result = wrk.wrk(proxy.url, READ_ONLY, clients=1000, seconds=20)
        requests, errors = result.requests, result.errors
    else:  # an async client instead, from the benchmarks
        urls = [proxy.url + path for path in READ_ONLY]
        ran = asyncio.run(load.load(urls, 1000, 20.0))
        requests, errors = ran.requests, ran.errors
    after = status(robot)
    frames = after["robot"]["counters"]["frames"] - before["robot"]["counters"]["frames"]
    answered = after["http"]["requests"] - before["http"]["requests"] - 1  # less this status
    per_frame = answered / (len(READ_ONLY) * frames)
    print(
        f"{requests} requests through nginx, the robot answered {answered} in {frames} "
        f"frames: {per_frame:.2f} per resource per frame"
    )
    assert errors == 0
    assert requests > 10 * answered  # the cache answered nearly all
    assert per_frame <= 2.0
