"""Test helpers for issue 32: a hostile robot server, hostile recordings, and the client run
in a child process whose peak memory is measured.

Load with ``tests.conftest.load_module``: the tests are not a package.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import resource
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from protocol.camera import EyeIntrinsics, StereoHeadModel
from protocol.headers import LaserData, Odometry
from protocol.reply import build_morduc_reply
from protocol.resources import parse_resource
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]
fakes: Any = load_module(Path(__file__).with_name("client_fakes.py"))
servers: Any = load_module(REPO / "tests" / "threaded_servers.py")

PEAK_LIMIT_MB = 600.0
"""The client's peak resident memory under any hostile input (issue 32)."""
WALL_LIMIT_S = 120.0
"""A child still running after this long has hung (the cases take a few seconds)."""
ADDRESS_SPACE_GUARD = 3 << 30
"""The child's address space is capped at 3 GiB, so a regression fails here rather than
taking the shared machine's memory (its peak is what the tests measure)."""
STILL = parse_resource("datilaserandimg.jpg")
EYE = EyeIntrinsics(width=fakes.EYE_W, height=fakes.EYE_H, fx=96.0, fy=96.0, cx=79.5, cy=59.5)
MODEL = StereoHeadModel(
    left=EYE,
    right=EYE,
    baseline_mm=120.0,
    head_forward_mm=100.0,
    head_height_mm=1000.0,
    laser_height_mm=300.0,
)
"""The camera model of :func:`good_reply`'s frames."""
FAST = ["--retries", "0", "--timeout", "300"]
"""No retries, and a timeout far beyond the wall limit: a bound that only the timeout
enforced would fail the test."""


def bomb_jpeg(width: int = 32000, height: int = 32000) -> bytes:
    """A JPEG of 630 bytes whose frame header declares ``width`` x ``height`` pixels."""
    ok, data = cv2.imencode(
        ".jpg", np.full((8, 16, 3), 90, np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 50]
    )
    assert ok
    jpeg = data.tobytes()
    at = jpeg.find(b"\xff\xc0")
    return jpeg[: at + 5] + height.to_bytes(2, "big") + width.to_bytes(2, "big") + jpeg[at + 9 :]


def bomb_reply(index: int = 0) -> bytes:
    """A well-framed ``datilaserandimg.jpg`` reply whose body is :func:`bomb_jpeg`."""
    odometry = Odometry(5000 + 100 * index, 0.0, 0.0, 0.0, 0, 300)
    return build_morduc_reply(STILL, bomb_jpeg(), odometry, LaserData((1000,) * 181))


def good_reply(index: int = 0) -> bytes:
    """A well-formed reply with a camera frame of its own (``index`` sets its TickCount)."""
    data: bytes = fakes.morduc_reply("/datilaserandimg.jpg", index)
    return data


def json_reply(body: bytes) -> bytes:
    return (
        b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
        b"Content-Length: " + str(len(body)).encode() + b"\r\n\r\n" + body
    )


CameraAnswer = Callable[[asyncio.StreamWriter], Awaitable[None]]
Frames = Callable[[int], bytes]


DOCUMENTS = (b"/drive.json", b"/status.json", b"/scan.json")
"""The other documents a client may ask for beside the frames: 404 here."""


class HostileRobot:
    """A raw TCP "robot": ``/camera.json`` answered by ``camera`` (a document's bytes, a
    coroutine writing the answer, or ``None`` for a 404), :data:`DOCUMENTS` by a 404, every
    other request by ``frames(index)``; keep-alive, as a Morduc server is."""

    def __init__(self, camera: CameraAnswer | bytes | None, frames: Frames = good_reply) -> None:
        self.camera = camera
        self.frames = frames
        self.requests = 0
        self._tcp = servers.RawTcpServer(self._handle)

    @property
    def url(self) -> str:
        url: str = self._tcp.url
        return url

    def __enter__(self) -> HostileRobot:
        self._tcp.__enter__()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._tcp.__exit__(*exc_info)

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        with contextlib.suppress(ConnectionError, asyncio.IncompleteReadError):
            while True:
                head = await reader.readuntil(b"\r\n\r\n")
                path = head.split(b" ", 2)[1]
                if path == b"/camera.json":
                    await self._camera(writer)
                    continue
                if path.split(b"?")[0] in DOCUMENTS:  # a bag's /drive.json, stereo scan probe
                    writer.write(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n")
                    await writer.drain()
                    continue
                writer.write(self.frames(self.requests))
                self.requests += 1
                await writer.drain()
        writer.close()

    async def _camera(self, writer: asyncio.StreamWriter) -> None:
        camera = self.camera
        if camera is None:
            writer.write(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n")
        elif isinstance(camera, bytes):
            writer.write(json_reply(camera))
        else:
            await camera(writer)
            return
        await writer.drain()


async def endless_json(writer: asyncio.StreamWriter) -> None:
    """A JSON body that never ends: no Content-Length, spaces for as long as it is read."""
    writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n\r\n[")
    chunk = b" " * 65536
    while True:
        writer.write(chunk)
        await writer.drain()


@dataclass(frozen=True)
class Finished:
    """How a child ``morduc-client`` ended."""

    code: int
    out: str
    err: str
    peak_mb: float
    """Its peak resident set (``ru_maxrss`` of this child alone, from ``wait4``)."""
    wall_s: float

    def lines(self) -> list[str]:
        """Its stderr's lines, without the log's time and level prefix."""
        return [line.split(": ", 1)[-1] for line in self.err.splitlines() if line.strip()]


def run_client(args: Sequence[str], tmp_path: Path) -> Finished:
    """``morduc-client ARGS`` in a child process, until it exits (at most
    :data:`WALL_LIMIT_S`); its exit code, output and peak memory."""
    out_path, err_path = tmp_path / "client.out", tmp_path / "client.err"
    started = time.monotonic()
    with out_path.open("wb") as out, err_path.open("wb") as err:
        child = subprocess.Popen(
            [sys.executable, "-m", "client.cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            cwd=REPO,
        )
    resource.prlimit(child.pid, resource.RLIMIT_AS, (ADDRESS_SPACE_GUARD, ADDRESS_SPACE_GUARD))
    while True:
        pid, status, usage = os.wait4(child.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - started > WALL_LIMIT_S:
            child.kill()
            os.wait4(child.pid, 0)
            child.returncode = -9
            raise AssertionError(f"morduc-client {' '.join(args)} ran past {WALL_LIMIT_S} s")
        time.sleep(0.05)
    child.returncode = os.waitstatus_to_exitcode(status)
    return Finished(
        child.returncode,
        out_path.read_text(errors="replace"),
        err_path.read_text(errors="replace"),
        usage.ru_maxrss / 1024.0,  # kB on Linux
        time.monotonic() - started,
    )
