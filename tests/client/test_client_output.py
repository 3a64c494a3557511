"""Outputs: frames.jsonl and JPEGs, the MJPEG re-server, Ctrl-C keeping what is written."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import aiohttp
import pytest

from client.output import INDEX_NAME, FrameWriter, RunStats
from client.restream import MjpegServer
from protocol.mjpeg import BOUNDARY as MJPEG_BOUNDARY
from tests.conftest import load_module

REPO = Path(__file__).resolve().parents[2]


fakes = load_module(Path(__file__).with_name("client_fakes.py"))


def test_frame_writer_numbers_frames_and_flushes_each_line(tmp_path: Path) -> None:
    (tmp_path / "frame_000009.jpg").write_bytes(b"stale")
    with FrameWriter(tmp_path) as writer:
        first = writer.write(b"\xff\xd8one\xff\xd9", {"resource": "stereo.jpg"})
        lines = (tmp_path / INDEX_NAME).read_text().splitlines()
        assert json.loads(lines[0]) == {"index": 1, "file": first.name, "resource": "stereo.jpg"}
        writer.write(b"\xff\xd8two\xff\xd9", {"resource": "stereo.fow.jpg"})
    assert sorted(p.name for p in tmp_path.glob("*.jpg")) == [
        "frame_000001.jpg",
        "frame_000002.jpg",
    ]
    assert (tmp_path / "frame_000002.jpg").read_bytes() == b"\xff\xd8two\xff\xd9"
    with pytest.raises(ValueError, match="closed"):
        writer.write(b"", {})


def test_summary_line_says_what_happened(tmp_path: Path) -> None:
    stats = RunStats(
        frames=3, malformed=1, refused=4, repeats=5, retries=2, busy_retries=6, interrupted=True
    )
    line = stats.summary(tmp_path)
    assert line.startswith(f"wrote 3 frames to {tmp_path} in ")
    assert (
        "1 malformed replies skipped, 4 HTTP refusals, 5 repeated frames skipped, "
        "2 connection retries, 6 429/503 retries (interrupted)"
    ) in line


async def test_mjpeg_stream_serves_the_latest_frame() -> None:
    server = MjpegServer("127.0.0.1", 0)
    await server.start()
    try:
        async with aiohttp.ClientSession() as session:
            async with session.get(server.url + "frame.jpg") as response:
                assert response.status == 503
            await server.publish(b"\xff\xd8first\xff\xd9")
            async with session.get(server.url + "frame.jpg") as response:
                assert await response.read() == b"\xff\xd8first\xff\xd9"
            async with session.get(server.url) as response:
                assert "/stream.mjpg" in await response.text()
            async with session.get(server.url + "stream.mjpg") as response:
                assert response.headers["Content-Type"] == (
                    f"multipart/x-mixed-replace; boundary={MJPEG_BOUNDARY}"
                )
                await server.publish(b"\xff\xd8second\xff\xd9")
                data = b""
                async with asyncio.timeout(5):
                    while b"second\xff\xd9" not in data:
                        data += await response.content.readany()
                assert data.startswith(f"--{MJPEG_BOUNDARY}\r\nContent-Type: image/jpeg".encode())
    finally:
        await server.stop()


@pytest.mark.slow
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_keeps_what_is_written(tmp_path: Path, stop_signal: signal.Signals) -> None:
    out = tmp_path / "run"
    with fakes.ScriptedServer([]) as server:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "client.cli",
                "run",
                "--url",
                server.url,
                "--frames",
                "500",
                "--rate",
                "20",
                "--out",
                str(out),
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        deadline = time.monotonic() + 30
        while len(list(out.glob("frame_*.jpg"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        process.send_signal(stop_signal)
        stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    assert b"Traceback" not in stderr
    records = [json.loads(line) for line in (out / INDEX_NAME).read_text().splitlines()]
    jpegs = sorted(out.glob("frame_*.jpg"))
    assert 3 <= len(records) < 500
    assert [r["file"] for r in records] == [p.name for p in jpegs]
    assert b"(interrupted)" in stdout
