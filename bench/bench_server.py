"""Requests/s and latency of datilaserandimg.jpg beside a bare aiohttp handler (the ceiling).

Both servers run as subprocesses on loopback; the load runs here, 1, 8 and 32 keep-alive
clients. Also reports the server's JPEG encodes per second beside its camera rate: encodes
follow the camera, not the requests. Target: >= 0.8 of the ceiling at 32 clients.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import urllib.request

from _load import free_port, load, start, stop


def status(port: int) -> dict[str, object]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/status.json") as response:
        data: dict[str, object] = json.loads(response.read())
        return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=4.0, help="per measurement")
    args = parser.parse_args()
    port = free_port()
    server = start(["-m", "server.cli", "--port", str(port)], port)
    bare_port = free_port()
    bare = start(
        [
            "bench/_bare_server.py",
            "--port",
            str(bare_port),
            "--copy-from",
            f"http://127.0.0.1:{port}/datilaserandimg.jpg",
        ],
        bare_port,
    )
    try:
        print(
            f"{'clients':>7} {'morduc rps':>11} {'bare rps':>9} {'ratio':>6} "
            f"{'p50 ms':>7} {'p99 ms':>7} {'bare p50':>8} {'bare p99':>8} {'errors':>6} "
            f"{'encodes/s':>9} {'camera Hz':>9}"
        )
        for clients in (1, 8, 32):
            before = status(port)
            ours = asyncio.run(
                load([f"http://127.0.0.1:{port}/datilaserandimg.jpg"], clients, args.seconds)
            )
            after = status(port)
            ceiling = asyncio.run(
                load([f"http://127.0.0.1:{bare_port}/datilaserandimg.jpg"], clients, args.seconds)
            )
            robot_b = before["robot"]
            robot_a = after["robot"]
            assert isinstance(robot_a, dict) and isinstance(robot_b, dict)
            encodes = robot_a["counters"]["jpeg_encodes"] - robot_b["counters"]["jpeg_encodes"]
            print(
                f"{clients:>7} {ours.rps:>11.0f} {ceiling.rps:>9.0f} "
                f"{ours.rps / ceiling.rps:>6.2f} {ours.p50:>7.2f} {ours.pct(0.99):>7.2f} "
                f"{ceiling.p50:>8.2f} {ceiling.pct(0.99):>8.2f} {ours.errors:>6} "
                f"{encodes / ours.seconds:>9.1f} {robot_a['frame_rate_hz']:>9.1f}"
            )
    finally:
        stop(server)
        stop(bare)


if __name__ == "__main__":
    main()
