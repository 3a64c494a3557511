"""Fused frames/s of the teleguide console beside the simulated server's own frame rate.

The server (640x480 per eye, 30 Hz camera) runs as a subprocess; the console runs here with
one page (a WebSocket client, as the browser's) receiving every frame it is sent. Baseline:
the frames the server captured in the same window (its counter in /status.json); a console
cannot fuse more camera frames than there are. Target: >= 25 fused frames/s of the left eye.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import statistics
import time
import urllib.request

import aiohttp
from _load import free_port, start, stop

from client.teleguide.options import TeleguideConfig
from client.teleguide.server import make_app, serve
from client.teleguide.session import FUSION_WORKERS, RobotSession
from commandline.runtime import keep_frame_buffers


def server_frames(port: int) -> int:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/status.json") as response:
        return int(json.loads(response.read())["robot"]["counters"]["frames"])


async def measure(robot_port: int, seconds: float) -> tuple[float, float, float, float]:
    """Fused/s, received/s, the server's frames/s and the median ms of one frame's fusion."""
    config = TeleguideConfig(url=f"http://127.0.0.1:{robot_port}", port=0)
    session = RobotSession(config, notice=print)
    await session.start()
    runner, port = await serve(make_app(session), "127.0.0.1", 0)
    origin = f"http://127.0.0.1:{port}"
    try:
        async with aiohttp.ClientSession() as http:
            async with http.get(origin + "/") as page:
                token = re.search(r'teleguide-token" content="([^"]+)"', await page.text())
            assert token is not None
            ws = await http.ws_connect(f"{origin}/ws?token={token[1]}", headers={"Origin": origin})
            while session.latest is None:  # warm up: the first frames, the rates read
                await asyncio.sleep(0.05)
            await asyncio.sleep(1.0)
            received = 0
            work_ms: list[float] = []
            fused_before = session.state.counters["fused"]
            frames_before = await asyncio.to_thread(server_frames, robot_port)
            started = time.perf_counter()
            async with asyncio.timeout(seconds + 5):
                while time.perf_counter() - started < seconds:
                    message = await ws.receive()
                    if message.type is aiohttp.WSMsgType.BINARY:
                        received += 1
                    elif message.type is aiohttp.WSMsgType.TEXT:
                        data = json.loads(message.data)
                        if data["type"] == "frame":
                            timings = data["telemetry"]["timings"]
                            work_ms.append(
                                timings["decode_ms"] + timings["fusion_ms"] + timings["encode_ms"]
                            )
            elapsed = time.perf_counter() - started
            frames_after = await asyncio.to_thread(server_frames, robot_port)
            fused = session.state.counters["fused"] - fused_before
            await ws.close()
        print(f"counters: {session.state.counters}")
        return (
            fused / elapsed,
            received / elapsed,
            (frames_after - frames_before) / elapsed,
            statistics.median(work_ms),
        )
    finally:
        await runner.cleanup()
        await session.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=8.0, help="measured window")
    args = parser.parse_args()
    keep_frame_buffers()  # as morduc-client's command line does
    port = free_port()
    server = start(["-m", "server.cli", "--port", str(port), "--scene", "lab"], port)
    try:
        fused, received, camera, work_ms = asyncio.run(measure(port, args.seconds))
    finally:
        stop(server)
    print(f"fused {fused:.1f} frames/s (left eye, 640x480), page received {received:.1f}/s")
    print(f"baseline: the server's own frame rate {camera:.1f} frames/s in the same window")
    print(f"ratio fused/server {fused / camera:.2f}; target >= 25 fused frames/s")
    print(
        f"one frame's decode + fusion + encode: median {work_ms:.1f} ms "
        f"({FUSION_WORKERS} workers: a ceiling of {FUSION_WORKERS * 1000 / work_ms:.0f} "
        "frames/s with a core each)"
    )


if __name__ == "__main__":
    main()
