"""One greedy client against a whole server (``morduc-server`` in a child process, its
defaults): however many half-sent requests it holds open, other clients are still served."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Iterator

import pytest

from server.process import SimulatedServer

GREEDY = "127.0.0.2"
HALF_SENT = 600
"""The greedy client's connections: more than the server takes in all (512)."""
PROBES = 58


@pytest.fixture
def robot() -> Iterator[SimulatedServer]:
    with SimulatedServer(scene="empty", extra_args=["--width", "160", "--height", "120"]) as s:
        yield s


async def hold_half_sent(port: int, stop: asyncio.Event, opened: list[int]) -> None:
    """One of the greedy client's connections: a request head begun and never finished,
    opened again as soon as the server closes it (after a tenth of a second, so that the
    load is half-sent requests held, not a flood of connects)."""
    while not stop.is_set():
        try:
            reader, writer = await asyncio.open_connection(
                "127.0.0.1", port, local_addr=(GREEDY, 0)
            )
        except OSError:
            await asyncio.sleep(0.1)
            continue
        opened[0] += 1
        try:
            writer.write(b"GET /laser.txt HTTP/1.1\r\nHost: robot\r\nX-Slow: ")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(reader.read(), 1.0)
        except OSError:
            pass
        finally:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()
        await asyncio.sleep(0.1)


async def probe(port: int, source: str) -> bytes:
    """A client of its own address asking for the laser reading: the status line it got."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port, local_addr=(source, 0))
    try:
        writer.write(b"GET /laser.txt HTTP/1.1\r\nHost: robot\r\nConnection: close\r\n\r\n")
        answer = await asyncio.wait_for(reader.read(), 10.0)
    finally:
        writer.close()
    return answer.split(b"\r\n", 1)[0]


async def status(port: int) -> dict[str, int]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port, local_addr=("127.0.0.9", 0))
    writer.write(b"GET /status.json HTTP/1.1\r\nHost: robot\r\nConnection: close\r\n\r\n")
    answer = await asyncio.wait_for(reader.read(), 10.0)
    writer.close()
    connections: dict[str, int] = json.loads(answer.split(b"\r\n\r\n", 1)[1])["connections"]
    return connections


@pytest.mark.slow
async def test_a_client_holding_600_half_sent_requests_locks_no_one_out(
    robot: SimulatedServer,
) -> None:
    stop = asyncio.Event()
    opened = [0]
    greedy = [
        asyncio.create_task(hold_half_sent(robot.port, stop, opened)) for _ in range(HALF_SENT)
    ]
    try:
        while opened[0] < HALF_SENT:  # every one of its connections has been tried
            await asyncio.sleep(0.05)
        answers = []
        for n in range(PROBES):  # each probe from an address of its own
            try:
                answers.append(await probe(robot.port, f"127.0.1.{n + 1}"))
            except (OSError, TimeoutError) as err:
                answers.append(repr(err).encode())
        during = await status(robot.port)
    finally:
        stop.set()
        await asyncio.gather(*greedy)
    served = [a for a in answers if a.endswith(b" 200 OK")]
    assert len(served) == PROBES, answers
    assert during["refused_client"] > 0
    assert during["most_from_one_client"] <= during["max_per_client"] == 64
