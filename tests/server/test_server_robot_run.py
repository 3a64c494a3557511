"""Every reply names the run of the robot server (``X-Morduc-Robot``): a restart is visible."""

from __future__ import annotations

import re

from protocol.names import ROBOT_HEADER

from .conftest import MakeClient

RUN = re.compile(r"[0-9a-f]{16}")


async def test_every_reply_names_this_run_and_another_run_another(make_client: MakeClient) -> None:
    client = await make_client(scene="empty")
    runs = set()
    paths = ("/datilaserandimg.jpg", "/laser.fow.txt", "/scan.json", "/status.json", "/", "/x.jpg")
    for path in paths:
        response = await client.get(path)
        assert response.status in (200, 404), path
        runs.add(response.headers[ROBOT_HEADER])
    head = await client.head("/stereo.jpg")
    runs.add(head.headers[ROBOT_HEADER])
    async with client.get("/stream.mjpg") as stream:
        runs.add(stream.headers[ROBOT_HEADER])
    moved = await client.post("/laser.fow.txt")  # 405
    runs.add(moved.headers[ROBOT_HEADER])
    (run,) = runs  # one value for the whole run, errors included
    assert RUN.fullmatch(run)
    other = await make_client(scene="empty")
    assert (await other.get("/laser.txt")).headers[ROBOT_HEADER] != run


async def test_the_step_clock_names_no_run_its_replies_being_the_same_bytes_every_run(
    make_client: MakeClient,
) -> None:
    client = await make_client(scene="empty", clock="steps")
    for path in ("/datilaserandimg.jpg", "/status.json", "/x.jpg"):
        assert ROBOT_HEADER not in (await client.get(path)).headers
